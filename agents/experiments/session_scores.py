"""Saved play sessions (``roundabout play``, :mod:`agents.media.sessions`) scored like the paper's
70 runs by 7 operators (success rate 88.6 %).

``roundabout score-sessions DIR`` (:func:`score_sessions`, :func:`format_scores`) reads every
session below DIR and prints the paper's statistic: sessions, success rate, the outcome breakdown
and the controller's final belief per session, then the sessions in the columns of
``roundabout reproduce --opponent`` (:func:`versus_rows`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.experiments.encounters import FAILURES, Summary, belief_crossings, versus_table
from agents.media.episode_file import QUIT, SESSION_FILE, result_from_dict
from roundabout_env import AGENTS, OUTCOMES


@dataclass
class SessionScore:
    """The scores of a set of sessions.

    Attributes:
        rows: one dict per session (name, human, opponent, outcome, steps, final_belief), by name.
        counts: outcome -> number of sessions.
        finished: sessions that ran to an outcome (not ended with Escape).
        successes: finished sessions that succeeded.
    """

    rows: list
    counts: dict
    finished: int
    successes: int

    @property
    def success_rate(self) -> float:
        """Successes over finished sessions (NaN if none finished)."""
        return self.successes / self.finished if self.finished else math.nan


def session_folders(root) -> list[Path]:
    """Every folder below ``root`` (itself included) that holds a session.json, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no sessions folder {str(root)!r}")
    return sorted(path.parent for path in root.rglob(SESSION_FILE))


def score_sessions(root) -> SessionScore:
    """Read every session below ``root`` and count outcomes (see :class:`SessionScore`)."""
    rows = []
    counts = {outcome: 0 for outcome in (*OUTCOMES, QUIT)}
    for folder in session_folders(root):
        data = json.loads((folder / SESSION_FILE).read_text())
        result = result_from_dict(data)
        human = data.get("human_agent")
        controller = data.get("controller_agent") or next((a for a in AGENTS if a != human), None)
        beliefs = result.beliefs.get(controller) or []
        policies = data.get("policies", {})
        counts[result.outcome] = counts.get(result.outcome, 0) + 1
        rows.append(
            {
                "name": str(folder.relative_to(root)) if folder != Path(root) else folder.name,
                "human": human,
                "opponent": policies.get(controller, "?"),
                "outcome": result.outcome,
                "steps": result.steps,
                "seconds": result.steps * float(data.get("dt", 0.25)),
                "final_belief": float(beliefs[-1]) if beliefs else None,
                "belief_crossings": belief_crossings(beliefs) if beliefs else None,
                "interactive": any(result.critical.get(controller) or []),
                "decision_ms": (
                    float(np.median(result.decision_times[controller]) * 1000.0)
                    if result.decision_times.get(controller)
                    else float("nan")
                ),
            }
        )
    finished = sum(n for outcome, n in counts.items() if outcome != QUIT)
    return SessionScore(rows=rows, counts=counts, finished=finished, successes=counts.get("success", 0))


def versus_rows(score: SessionScore) -> list[tuple]:
    """The finished sessions as rows of :func:`agents.experiments.encounters.versus_table` (the columns of
    ``roundabout reproduce --opponent``), one per controller policy, the person as the opponent:
    (opponent, Summary, share of sessions whose belief P2 crossed 0.5)."""
    rows = []
    finished = [row for row in score.rows if row["outcome"] != QUIT]
    for controller in sorted({row["opponent"] for row in finished}):
        mine = [row for row in finished if row["opponent"] == controller]
        outcomes = [row["outcome"] for row in mine]
        crossings = [row.get("belief_crossings") for row in mine]
        times = [row.get("decision_ms", float("nan")) for row in mine]
        summary = Summary(
            ego=controller,
            encounters=len(mine),
            successes=outcomes.count("success"),
            failures={failure: outcomes.count(failure) for failure in FAILURES},
            interactive=sum(bool(row.get("interactive")) for row in mine),
            median_decision_ms=float(np.nanmedian(times))
            if not all(math.isnan(t) for t in times)
            else math.nan,
        )
        crossed = None if any(c is None for c in crossings) else sum(c > 0 for c in crossings) / len(mine)
        rows.append(("human (keyboard)", summary, crossed))
    return rows


def format_scores(score: SessionScore) -> str:
    """The per-session table, then sessions, success rate and the outcome breakdown, as text."""
    header = ("session", "person", "controller", "outcome", "time [s]", "final P2")
    body = [
        (
            row["name"],
            str(row["human"]),
            str(row["opponent"]),
            row["outcome"],
            f"{row['seconds']:.2f}",
            "-" if row["final_belief"] is None else f"{row['final_belief']:.2f}",
        )
        for row in score.rows
    ]
    widths = [max(len(cells[i]) for cells in [header, *body]) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(width) for cell, width in zip(cells, widths)).rstrip()
        for cells in [header, *body]
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    quit_count = score.counts.get(QUIT, 0)
    lines.append("")
    lines.append(f"sessions: {len(score.rows)} ({score.finished} finished, {quit_count} ended with Escape)")
    if score.finished:
        lines.append(
            f"success rate: {score.successes}/{score.finished} = {100 * score.success_rate:.1f} % "
            "of finished sessions (paper: 88.6 % of 70)"
        )
    else:
        lines.append("success rate: - (no finished sessions)")
    breakdown = ", ".join(f"{outcome} {n}" for outcome, n in score.counts.items() if n)
    lines.append(f"outcomes: {breakdown or '-'}")
    finals = [row["final_belief"] for row in score.rows if row["final_belief"] is not None]
    if finals:
        type2 = sum(1 for p in finals if p >= 0.5)
        lines.append(
            f"controller's final belief P2: mean {np.mean(finals):.2f}; "
            f"judged type-2 (P2 >= 0.5) in {type2} of {len(finals)}"
        )
    versus = versus_rows(score)
    if versus:
        lines.append("")
        lines.append("in the columns of `roundabout reproduce --opponent` (the person as the opponent):")
        lines.append(versus_table(versus))
    return "\n".join(lines)
