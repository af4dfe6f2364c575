"""The paper's closed-loop experiment: many seeded random encounters, an ego policy against the
paper's test opponent (a level-k driver of random type), summarised as success rates.

Each encounter is one seed: the scenario, the opponent's type and every policy seed derive from
it, so the same seed is the same encounter for every ego policy and any worker count. Finished
encounters are appended to a JSON-lines file as they complete (:class:`agents.experiments.records.RecordFile`,
each record with its settings: ego, opponent, config hash, package version); a rerun keeps those
of the same settings and plays only the missing seeds (resume), and stops on records of other
settings rather than mix them in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import roundabout_env
from agents.binomial import sign_test_p_value, wilson_interval
from agents.experiments.parallel import imap_ordered
from agents.experiments.records import RecordFile
from agents.policy import model_fingerprint
from roundabout_env import OUTCOMES, RoundaboutConfig

OPPONENT = "mixed"
FAILURES = tuple(outcome for outcome in OUTCOMES if outcome != "success")
#: The fields of an encounter record (besides its settings).
RECORD_FIELDS = (
    "ego",
    "seed",
    "opponent_type",
    "outcome",
    "results",
    "finish_step",
    "steps",
    "interactive",
    "critical_steps",
    "final_belief",
    "decision_ms",
)


@lru_cache(maxsize=4)
def _env(config: RoundaboutConfig):
    return roundabout_env.parallel_env(config=config)


def belief_crossings(beliefs: list[float]) -> int:
    """How often a belief history P2(t) changes side of 0.5 (values of exactly 0.5, like the
    prior, belong to neither side): 0 for a belief that only ever leaves the prior one way."""
    sides = [p > 0.5 for p in beliefs if p != 0.5]
    return sum(a != b for a, b in zip(sides, sides[1:]))


def run_encounter(job: tuple) -> dict:
    """Play encounter ``seed`` with ``ego`` as car_0 against opponents; a JSON-able record.
    ``job`` is (ego, seed), (ego, seed, config) or (ego, seed, config, opponent spec) (default:
    the default RoundaboutConfig and the mixed opponent). With ``config.n_cars`` = N, each of
    car_1 .. car_{N-1} is its own opponent of that spec, reset with its own seed (the mixed
    opponent draws its type per car); ``opponent_type`` is then the list of their types (one
    int for two cars, as before), ``final_beliefs`` the ego's last P2 about each other car.
    ``decision_times_ms`` holds every decision time of the ego [ms]."""
    from agents.experiments.opponents import make_opponent
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    ego, seed = job[:2]
    config = job[2] if len(job) > 2 else RoundaboutConfig()
    spec = job[3] if len(job) > 3 else OPPONENT
    env = _env(config)
    opponents = {agent: make_opponent(spec) for agent in env.possible_agents[1:]}
    result = run_episode(env, {"car_0": make_policy(ego), **opponents}, seed=seed)
    beliefs = result.beliefs.get("car_0")
    types = [getattr(opponent, "k", None) for opponent in opponents.values()]
    times = [round(1000.0 * t, 4) for t in result.decision_times["car_0"]]
    ego_beliefs = result.car_beliefs.get("car_0", {})
    return {
        "ego": ego,
        "seed": seed,
        "opponent_type": types[0] if config.n_cars == 2 else types,
        "final_beliefs": {agent: values[-1] for agent, values in ego_beliefs.items() if values} or None,
        "decision_times_ms": times,
        "belief_crossings": belief_crossings(beliefs) if beliefs else None,
        "opponent_switch_step": getattr(opponents.get("car_1"), "switch_step", None),
        "outcome": result.outcome,
        "results": result.results,
        "finish_step": result.finish_step,
        "steps": result.steps,
        "interactive": result.interactive,
        "critical_steps": sum(result.critical.get("car_0", [])),
        "final_belief": result.beliefs["car_0"][-1] if result.beliefs.get("car_0") else None,
        "decision_ms": float(np.median(result.decision_times["car_0"]) * 1000.0),
    }


def encounter_settings(ego: str, config: RoundaboutConfig | None = None, opponent: str = OPPONENT) -> dict:
    """What an encounter record of ``ego`` depends on besides its seed (the ego's model file too,
    for a policy that drives with one: other weights are other results; the opponent by its
    canonical spec, :func:`agents.experiments.opponents.canonical_spec`, parameters included)."""
    from agents.experiments.opponents import canonical_spec
    from agents.registry import make_policy

    config = config or RoundaboutConfig()
    return {
        "ego": ego,
        "opponent": canonical_spec(opponent),
        "config_hash": config.config_hash(),
        "package_version": roundabout_env.__version__,
        "model": model_fingerprint(make_policy(ego)),
    }


def _seed_of(record: dict) -> int:
    """The key of an encounter record; KeyError/TypeError for an incomplete one."""
    missing = [name for name in RECORD_FIELDS if name not in record]
    if missing:
        raise KeyError(missing)
    seed = record["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or record["outcome"] not in OUTCOMES:
        raise ValueError(f"seed {seed!r}, outcome {record['outcome']!r}")
    return seed


def encounter_file(
    path: Path,
    ego: str,
    overwrite: bool = False,
    config: RoundaboutConfig | None = None,
    opponent: str = OPPONENT,
) -> RecordFile:
    """The results file of ``ego``'s encounters against ``opponent``."""
    return RecordFile(path, encounter_settings(ego, config, opponent), key=_seed_of, overwrite=overwrite)


def load_records(
    path: Path, ego: str, config: RoundaboutConfig | None = None, opponent: str = OPPONENT
) -> dict[int, dict]:
    """Finished encounters of ``ego`` against ``opponent`` in a JSON-lines file, by seed (lines that
    are not complete records are dropped with a warning; records of other settings raise
    :class:`agents.experiments.records.StaleResultsError`)."""
    return encounter_file(path, ego, config=config, opponent=opponent).load()


def run_encounters(
    ego: str,
    seeds: list[int],
    path: Path,
    workers: int = 1,
    overwrite: bool = False,
    config: RoundaboutConfig | None = None,
    opponent: str = OPPONENT,
) -> list[dict]:
    """Records of ``ego`` against ``opponent`` (a spec, :mod:`agents.experiments.opponents`; default: the
    mixed opponent) on ``seeds`` in ``config`` (default: the default config): loaded from
    ``path`` where finished, run (and appended) otherwise; ``overwrite`` deletes ``path`` first."""
    config = config or RoundaboutConfig()
    store = encounter_file(path, ego, overwrite, config, opponent)
    done = store.load()
    jobs = [(ego, seed, config, opponent) for seed in seeds if seed not in done]
    if jobs:
        for record in imap_ordered(run_encounter, jobs, workers=workers, description=f"{ego} vs {opponent}"):
            done[record["seed"]] = store.append(record)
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
    #: The 90th percentile of all the ego's decision times [ms] (None for records without them).
    p90_decision_ms: float | None = None
    #: The median of all the ego's decision times [ms] (None for records without them).
    pooled_median_ms: float | None = None
    #: Encounters in which the ego (car_0) itself reached its objective, whatever the others did.
    ego_objective: int = 0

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
            "decision_ms_all_median": self.pooled_median_ms,
            "decision_ms_all_p90": self.p90_decision_ms,
            "ego_objective": self.ego_objective,
        }


def summarise(ego: str, records: list[dict], interactive_seeds: set[int] | None = None) -> Summary:
    """Summary of records; ``interactive_seeds`` (from an adaptive run) counts interactive encounters."""
    outcomes = [r["outcome"] for r in records]
    if interactive_seeds is None:
        interactive_seeds = {r["seed"] for r in records if r["interactive"]}
    pooled = None
    if records and all("decision_times_ms" in r for r in records):
        pooled = np.concatenate([np.asarray(r["decision_times_ms"], dtype=float) for r in records])
    has_times = pooled is not None and len(pooled) > 0
    return Summary(
        ego=ego,
        encounters=len(records),
        successes=outcomes.count("success"),
        failures={failure: outcomes.count(failure) for failure in FAILURES},
        interactive=sum(r["seed"] in interactive_seeds for r in records),
        median_decision_ms=float(np.median([r["decision_ms"] for r in records])) if records else float("nan"),
        p90_decision_ms=float(np.percentile(pooled, 90)) if has_times else None,
        pooled_median_ms=float(np.median(pooled)) if has_times else None,
        ego_objective=sum(r.get("results", {}).get("car_0") == "objective" for r in records),
    )


def markdown_table(summaries: list[Summary], cars: int | None = None) -> str:
    """The results as a markdown table, one row per ego policy. With ``cars`` (an N-car run) a
    first column gives N, a column the share of encounters in which the ego itself reached its
    objective (success needs every car there), and the decision time is the median and 90th
    percentile of all the ego's decisions; without it, the two-car table (median of the
    encounters' medians)."""
    header = (
        "| ego (car_0) | encounters | success | 95 % Wilson | "
        + " | ".join(FAILURES)
        + " | interactive | ms/decision |"
    )
    rule = "|---|---:|---:|---|" + "---:|" * len(FAILURES) + "---:|---:|"
    if cars is not None:
        header = "| cars " + header.replace("ms/decision |", "ego at objective | median ms | p90 ms |")
        rule = "|---:" + rule + "---:|---:|"
    rows = [header, rule]
    for s in summaries:
        low, high = s.interval
        failures = " | ".join(str(s.failures[f]) for f in FAILURES)
        row = (
            f"| {s.ego} | {s.encounters} | {100 * s.success_rate:.1f} % | "
            f"{100 * low:.1f}–{100 * high:.1f} % | {failures} | "
            f"{100 * s.interactive / max(1, s.encounters):.0f} % | "
        )
        if cars is None:
            rows.append(row + f"{s.median_decision_ms:.2f} |")
        else:
            median = "–" if s.pooled_median_ms is None else f"{s.pooled_median_ms:.2f}"
            p90 = "–" if s.p90_decision_ms is None else f"{s.p90_decision_ms:.2f}"
            ego = f"{100 * s.ego_objective / max(1, s.encounters):.1f} %"
            rows.append(f"| {cars} " + row + f"{ego} | {median} | {p90} |")
    return "\n".join(rows)


@dataclass
class PairedComparison:
    """Two egos on the same encounters: ``only_first`` encounters succeed with the first only,
    ``only_second`` with the second only; the rest agree (both succeed or both fail)."""

    first: str
    second: str
    subset: str
    encounters: int
    both: int
    only_first: int
    only_second: int

    @property
    def p_value(self) -> float:
        return sign_test_p_value(self.only_first, self.only_second)

    def to_dict(self) -> dict:
        return {**self.__dict__, "p_value": self.p_value}


def paired_comparisons(
    first: str, first_records: list[dict], second: str, second_records: list[dict]
) -> list[PairedComparison]:
    """The comparison of two egos' records over their common seeds: all encounters, and split by
    the opponent's type (type-1, type-2)."""
    a = {r["seed"]: r for r in first_records}
    b = {r["seed"]: r for r in second_records}
    seeds = sorted(set(a) & set(b))
    out = []
    for subset, keep in (
        ("all", lambda r: True),
        ("vs type-1", lambda r: r["opponent_type"] == 1),
        ("vs type-2", lambda r: r["opponent_type"] == 2),
    ):
        chosen = [seed for seed in seeds if keep(a[seed])]
        wins_a = [a[seed]["outcome"] == "success" for seed in chosen]
        wins_b = [b[seed]["outcome"] == "success" for seed in chosen]
        out.append(
            PairedComparison(
                first,
                second,
                subset,
                len(chosen),
                both=sum(x and y for x, y in zip(wins_a, wins_b)),
                only_first=sum(x and not y for x, y in zip(wins_a, wins_b)),
                only_second=sum(y and not x for x, y in zip(wins_a, wins_b)),
            )
        )
    return out


def paired_table(comparisons: list[PairedComparison]) -> str:
    """Paired comparisons as a markdown table: success of each ego on the same encounters, the
    encounters only one of them wins, and the exact binomial p-value of that split."""
    rows = [
        "| A | B | encounters | A success | B success | only A | only B | p (exact binomial) |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for c in comparisons:
        rate_a = 100 * (c.both + c.only_first) / max(1, c.encounters)
        rate_b = 100 * (c.both + c.only_second) / max(1, c.encounters)
        rows.append(
            f"| {c.first} | {c.second} | {c.encounters} ({c.subset}) | {rate_a:.1f} % | {rate_b:.1f} % | "
            f"{c.only_first} | {c.only_second} | {c.p_value:.3g} |"
        )
    return "\n".join(rows)


def crossing_share(records: list[dict]) -> float | None:
    """The share of encounters in which the ego's belief P2 crossed 0.5 at least once
    (:func:`belief_crossings`); None for an ego without a belief (or records without the count)."""
    counts = [r.get("belief_crossings") for r in records]
    if not counts or any(count is None for count in counts):
        return None
    return sum(count > 0 for count in counts) / len(counts)


def versus_table(rows: list[tuple[str, Summary, float | None]]) -> str:
    """Ego × opponent results as a markdown table: one row per (opponent, summary of an ego,
    share of encounters whose belief P2 crossed 0.5)."""
    header = (
        "| opponent (car_1) | ego (car_0) | encounters | success | 95 % Wilson | "
        + " | ".join(FAILURES)
        + " | P2 crossed 0.5 | ms/decision |"
    )
    lines = [header, "|---|---|---:|---:|---|" + "---:|" * len(FAILURES) + "---:|---:|"]
    for opponent, s, crossed in rows:
        low, high = s.interval
        failures = " | ".join(str(s.failures[f]) for f in FAILURES)
        shown = "–" if crossed is None else f"{100 * crossed:.1f} %"
        lines.append(
            f"| {opponent} | {s.ego} | {s.encounters} | {100 * s.success_rate:.1f} % | "
            f"{100 * low:.1f}–{100 * high:.1f} % | {failures} | {shown} | {s.median_decision_ms:.2f} |"
        )
    return "\n".join(lines)
