"""``roundabout checksums``: check (or, after retraining, regenerate) the manifest of the shipped models."""

from __future__ import annotations

import sys

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "checksums",
        help="check the shipped models against agents/models/SHA256SUMS (--update: rewrite it)",
        description="Check that the shipped models (explicit.pt, ppo_mixed.zip, dqn_mixed.zip) match the "
        "SHA-256 "
        "checksums in agents/models/SHA256SUMS, which every load of a shipped model checks. After retraining "
        "a "
        "shipped model, run with --update to rewrite the manifest from the files.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "--update", action="store_true", help="rewrite SHA256SUMS from the model files as they are now"
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    from agents.checksums import MODELS_DIR, mismatches, write_manifest

    if args.update:
        missing = [problem for problem in mismatches() if problem.endswith("is missing")]
        if missing:
            print("checksums: " + "; ".join(missing), file=sys.stderr)
            return 2
        print(f"wrote {write_manifest()}")
        return 0
    problems = mismatches()
    for problem in problems:
        print(f"checksums: {problem}", file=sys.stderr)
    if not problems:
        print(f"the shipped models in {MODELS_DIR} match SHA256SUMS")
    return 2 if problems else 0
