"""``roundabout score-sessions DIR``: score saved play sessions like the paper's 70 runs."""

from __future__ import annotations

import json

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "score-sessions",
        help="score saved play sessions (success rate, outcomes, final beliefs)",
        description="Read every session saved by `roundabout play` below DIR and print one row per session "
        "(outcome, time, the controller's final belief P2 that the person drove like a type-2 driver), then "
        "the number of sessions, the success rate (paper: 88.6 % of 70 runs) and the outcome breakdown. "
        "Sessions ended with Esc are listed but not counted in the success rate.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "dir", metavar="DIR", help="folder of sessions (searched recursively for session.json)"
    )
    parser.add_argument("--json", action="store_true", help="print the scores as JSON instead of a table")
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.experiments.session_scores import format_scores, score_sessions

    score = score_sessions(args.dir)
    if not score.rows:
        print(f"no sessions (session.json files) below {args.dir}")
        return 1
    if args.json:
        summary = {
            "sessions": len(score.rows),
            "finished": score.finished,
            "successes": score.successes,
            "success_rate": score.success_rate if score.finished else None,
            "outcomes": {k: v for k, v in score.counts.items() if v},
            "rows": score.rows,
        }
        print(json.dumps(summary, indent=1))
    else:
        print(format_scores(score))
    return 0
