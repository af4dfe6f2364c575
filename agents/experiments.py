"""The paper's closed-loop experiment: many seeded random encounters, an ego policy against the
paper's test opponent (a level-k driver of random type), summarised as success rates.

Each encounter is one seed: the scenario, the opponent's type and every policy seed derive from
it, so the same seed is the same encounter for every ego policy and any worker count. Finished
encounters are appended to a JSON-lines file as they complete; a rerun skips them (resume).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from roundabout_env import OUTCOMES

from .parallel import imap_ordered

OPPONENT = "mixed"
FAILURES = tuple(outcome for outcome in OUTCOMES if outcome != "success")


@lru_cache(maxsize=1)
def _env():
    import roundabout_env

    return roundabout_env.parallel_env()


def run_encounter(job: tuple[str, int]) -> dict:
    """Play encounter ``seed`` with ``ego`` as car_0 against the mixed opponent; a JSON-able record."""
    from . import make_policy, run_episode

    ego, seed = job
    opponent = make_policy(OPPONENT)
    result = run_episode(_env(), {"car_0": make_policy(ego), "car_1": opponent}, seed=seed)
    return {
        "ego": ego,
        "seed": seed,
        "opponent_type": opponent.k,
        "outcome": result.outcome,
        "results": result.results,
        "finish_step": result.finish_step,
        "steps": result.steps,
        "interactive": result.interactive,
        "critical_steps": sum(result.critical.get("car_0", [])),
        "final_belief": result.beliefs["car_0"][-1] if result.beliefs.get("car_0") else None,
        "decision_ms": float(np.median(result.decision_times["car_0"]) * 1000.0),
    }


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z**2 / trials
    centre = (p + z**2 / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def load_records(path: Path) -> dict[int, dict]:
    """Finished encounters of a JSON-lines file, by seed (a torn last line is ignored)."""
    records = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            records[record["seed"]] = record
    return records


def _drop_torn_tail(path: Path) -> None:
    """Cut a last line that an interruption left without its newline, so appends start clean."""
    if path.exists():
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            path.write_bytes(data[: data.rfind(b"\n") + 1])


def run_encounters(ego: str, seeds: list[int], path: Path, workers: int = 1) -> list[dict]:
    """Records of ``ego`` on ``seeds``: loaded from ``path`` where finished, run (and appended) otherwise."""
    done = load_records(path)
    todo = [seed for seed in seeds if seed not in done]
    if todo:
        path.parent.mkdir(parents=True, exist_ok=True)
        _drop_torn_tail(path)
        with path.open("a") as sink:
            jobs = [(ego, seed) for seed in todo]
            for record in imap_ordered(run_encounter, jobs, workers=workers, description=f"{ego} vs {OPPONENT}"):
                sink.write(json.dumps(record) + "\n")
                sink.flush()
                done[record["seed"]] = record
    return [done[seed] for seed in seeds]


@dataclass
class Summary:
    """Success rate and failure breakdown of one ego policy over a set of encounters."""

    ego: str
    encounters: int
    successes: int
    failures: dict
    interactive: int
    median_decision_ms: float

    @property
    def success_rate(self) -> float:
        return self.successes / self.encounters if self.encounters else 0.0

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.encounters)

    def to_dict(self) -> dict:
        low, high = self.interval
        return {
            "ego": self.ego,
            "encounters": self.encounters,
            "success_rate": self.success_rate,
            "wilson95": [low, high],
            "failures": self.failures,
            "interactive": self.interactive,
            "median_decision_ms": self.median_decision_ms,
        }


def summarise(ego: str, records: list[dict], interactive_seeds: set[int] | None = None) -> Summary:
    """Summary of records; ``interactive_seeds`` (from an adaptive run) counts interactive encounters."""
    outcomes = [r["outcome"] for r in records]
    if interactive_seeds is None:
        interactive_seeds = {r["seed"] for r in records if r["interactive"]}
    return Summary(
        ego=ego,
        encounters=len(records),
        successes=outcomes.count("success"),
        failures={failure: outcomes.count(failure) for failure in FAILURES},
        interactive=sum(r["seed"] in interactive_seeds for r in records),
        median_decision_ms=float(np.median([r["decision_ms"] for r in records])) if records else float("nan"),
    )


def markdown_table(summaries: list[Summary]) -> str:
    """The results as a markdown table, one row per ego policy."""
    header = "| ego (car_0) | encounters | success | 95 % Wilson | " + " | ".join(FAILURES) + " | interactive | ms/decision |"
    rule = "|---|---:|---:|---|" + "---:|" * len(FAILURES) + "---:|---:|"
    rows = [header, rule]
    for s in summaries:
        low, high = s.interval
        failures = " | ".join(str(s.failures[f]) for f in FAILURES)
        rows.append(
            f"| {s.ego} | {s.encounters} | {100 * s.success_rate:.1f} % | {100 * low:.1f}–{100 * high:.1f} % | "
            f"{failures} | {100 * s.interactive / max(1, s.encounters):.0f} % | {s.median_decision_ms:.2f} |"
        )
    return "\n".join(rows)
