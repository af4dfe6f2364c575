"""Agent-vs-agent tournaments: every ordered pairing on the same seeded encounters.

For policies P and opponents Q (by default Q = P), every ordered pairing (A, B) with A in P
driving car_0 and B in Q driving car_1 plays the same encounters, reset seeds
``seed, seed + 1, ..., seed + episodes - 1`` (each car's policy is reseeded from the encounter
seed by :func:`roundabout_env.encounter_seeds`). Per pairing it reports the rates of the six episode
outcomes (success, collision, off_road, marking, deadlock, timeout), each car's mean time to its
objective (over the encounters in which it reached it) and each car's mean time per decision.

The work is cut into jobs of ``chunk`` encounters of one pairing, run by
:func:`agents.experiments.parallel.imap_ordered` on worker processes or on Ray, in order; a chunk's outcomes
depend only on its seeds, so the outcome columns are identical for any worker count and either
backend. The timing columns (``decision_ms_*``) are wall-clock measurements and are not.

Written under ``out``, which one run at a time holds (:func:`agents.outputs.folder_lock`):
``pairings.jsonl`` (one line per finished pairing, with every encounter's outcome and the
settings; a rerun keeps the pairings of the same settings and plays only the missing ones, and
stops on pairings of other settings rather than mix them in: see :mod:`agents.experiments.records`),
``tournament.json`` (the settings, for reading), and, once all pairings are done, ``results.csv``,
``results.json``, ``results.md`` (markdown tables) and ``heatmap.png`` (success rate).
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import roundabout_env
from agents.errors import user_input
from agents.experiments.parallel import check_ray_address, imap_ordered
from agents.experiments.records import RecordFile
from agents.outputs import folder_lock, output_folder
from agents.policy import model_fingerprint
from agents.registry import make_policy
from roundabout_env import OUTCOMES, RoundaboutConfig
from roundabout_env.config import coerce_config

#: Columns of a pairing's summary that depend only on the seeds (identical for any worker count).
OUTCOME_COLUMNS = ("car_0", "car_1", "episodes", *OUTCOMES, "time_to_objective_0", "time_to_objective_1")
#: Wall-clock columns (milliseconds per decision of car_0 and car_1): not reproducible.
TIMING_COLUMNS = ("decision_ms_0", "decision_ms_1")
COLUMNS = OUTCOME_COLUMNS + TIMING_COLUMNS


def make_spec_policy(spec: str):
    """A policy from a tournament spec: a name known to ``make_policy``, ``NAME:key=value...`` for
    one with parameters (:mod:`agents.experiments.opponents`, e.g. ``quantal:k=2:temperature=1``), or
    ``sb3:PATH`` for a saved stable-baselines3 model."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"a policy spec must be a non-empty string, got {spec!r}")
    if spec.startswith("sb3:"):
        return make_policy("sb3", path=spec[4:], label=spec)
    return make_policy(spec)


def parse_specs(text: str | list | tuple, option: str = "policies") -> list[str]:
    """``"a,b,c"`` (or a list) as a list of specs, in order; a ValueError naming ``option`` for an
    empty item or a spec given twice (the tables have one row and one column per spec)."""
    specs = [str(item).strip() for item in (text.split(",") if isinstance(text, str) else list(text))]
    repeated = sorted({spec for spec in specs if specs.count(spec) > 1})
    if not specs or not all(specs) or repeated:
        raise ValueError(
            f"{option} must name each policy once, separated by single commas, got {text!r}"
            + (f" ({repeated} repeated)" if repeated else "")
        )
    return specs


def check_specs(policies: list[str], opponents: list[str], config: RoundaboutConfig) -> dict[str, str]:
    """Build each policy once and reset it as the car it drives in ``config`` (car_0 for
    ``policies``, car_1 for ``opponents``), so that an unknown name, a bad parameter, a
    missing/corrupt model file or a model of another config fails before any encounter is
    played (the error lists the known names). Returns the model file checksum of each policy
    that drives with one (:func:`agents.policy.model_fingerprint`)."""
    models = {}
    for agent, specs in (("car_0", policies), ("car_1", opponents)):
        for spec in specs:
            try:
                policy = make_spec_policy(spec)
                policy.reset(agent, config, seed=0)
            except (ValueError, TypeError, FileNotFoundError) as error:
                raise type(error)(f"tournament policy {spec!r}: {error}") from None
            fingerprint = model_fingerprint(policy)
            if fingerprint is not None:
                models[spec] = fingerprint
    return models


@dataclass(frozen=True)
class Job:
    """``chunk`` encounters of one pairing."""

    pairing: int
    car_0: str
    car_1: str
    seeds: tuple[int, ...]
    scenario: str | None
    config: dict | None


def run_job(job: Job) -> list[dict]:
    """Play a job's encounters; one record per encounter (module level, for worker processes)."""
    import roundabout_env
    from agents.experiments.runner import run_episode

    env = roundabout_env.parallel_env(config=job.config)
    policies = {"car_0": make_spec_policy(job.car_0), "car_1": make_spec_policy(job.car_1)}
    records = []
    try:
        for seed in job.seeds:
            result = run_episode(env, policies, seed=seed, scenario=job.scenario)
            records.append(
                {
                    "seed": seed,
                    "outcome": result.outcome,
                    "steps": result.steps,
                    "finish_step": [result.finish_step["car_0"], result.finish_step["car_1"]],
                    "decision_seconds": [
                        sum(result.decision_times["car_0"]),
                        sum(result.decision_times["car_1"]),
                    ],
                    "decisions": [len(result.decision_times["car_0"]), len(result.decision_times["car_1"])],
                }
            )
    finally:
        env.close()
    return records


def summarize(car_0: str, car_1: str, records: list[dict], dt: float) -> dict:
    """A pairing's summary row (the COLUMNS) from its encounter records."""
    n = len(records)
    row: dict = {"car_0": car_0, "car_1": car_1, "episodes": n}
    for outcome in OUTCOMES:
        row[outcome] = sum(r["outcome"] == outcome for r in records) / n
    for car in (0, 1):
        finished = [r["finish_step"][car] for r in records if r["finish_step"][car] is not None]
        row[f"time_to_objective_{car}"] = round(sum(finished) * dt / len(finished), 6) if finished else None
    for car in (0, 1):
        decisions = sum(r["decisions"][car] for r in records)
        seconds = sum(r["decision_seconds"][car] for r in records)
        row[f"decision_ms_{car}"] = round(1000.0 * seconds / decisions, 4) if decisions else None
    return row


def outcome_table(rows: list[dict]) -> list[dict]:
    """The reproducible part of summary rows (drops the timing columns)."""
    return [{key: row[key] for key in OUTCOME_COLUMNS} for row in rows]


def _pairing_key(entry: dict) -> tuple[str, str]:
    """The key of a pairings.jsonl record; KeyError/TypeError/ValueError for an incomplete one."""
    row = entry["row"]
    missing = [column for column in COLUMNS if column not in row]
    if missing or not isinstance(entry["outcomes"], list) or len(entry["outcomes"]) != row["episodes"]:
        raise ValueError(f"incomplete pairing record (missing {missing})")
    return row["car_0"], row["car_1"]


def _check_counts(**counts: tuple[int, int]) -> None:
    """Each ``name=(value, least)`` must be an int >= least (a ValueError naming it otherwise)."""
    for name, (value, low) in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _jobs(pending: list[tuple[str, str]], seeds: list[int], chunk: int, scenario, config) -> list[Job]:
    """The jobs of the pending pairings, ``chunk`` encounters each, pairing after pairing."""
    config_dict = None if config == RoundaboutConfig() else config.to_dict()
    return [
        Job(index, a, b, tuple(seeds[start : start + chunk]), scenario, config_dict)
        for index, (a, b) in enumerate(pending)
        for start in range(0, len(seeds), chunk)
    ]


def _by_pairing(finished_jobs, jobs_per_pairing: int):
    """The records of finished jobs (in job order) grouped into one list per pairing, each list
    yielded as soon as its pairing's last job is done (so a pairing is saved when it finishes)."""
    records: list[dict] = []
    for job_index, job_records in enumerate(finished_jobs):
        records.extend(job_records)
        if (job_index + 1) % jobs_per_pairing == 0:
            yield records
            records = []


def run_tournament(
    policies: list[str] | str,
    episodes: int,
    out: str | Path,
    opponents: list[str] | str | None = None,
    workers: int = 1,
    seed: int = 0,
    chunk: int = 10,
    scenario: str | None = None,
    config: RoundaboutConfig | dict | None = None,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> dict:
    """Play (or resume) a tournament and write its tables; returns the results (as results.json).

    Args:
        policies: specs of the car_0 policies ("level1,ppo" or a list; ``sb3:PATH`` for a model).
        episodes: encounters per pairing.
        out: output directory.
        opponents: specs of the car_1 policies (default: the same as ``policies``).
        workers: worker processes (or Ray tasks in flight).
        seed: the first encounter seed.
        chunk: encounters per job (does not change the results).
        scenario: None (seeded random encounters) or a scenario name.
        config: the env's config (None: defaults).
        backend, address: see :func:`agents.experiments.parallel.imap_ordered`.
        progress: show a progress bar.
        overwrite: delete the finished pairings in ``out`` first (otherwise pairings of the same
            settings are kept, and pairings of other settings are an error).
    """
    with user_input():  # everything given is checked before any work starts
        policies = parse_specs(policies, "policies")
        opponents = policies if opponents is None else parse_specs(opponents, "opponents")
        _check_counts(episodes=(episodes, 1), chunk=(chunk, 1), workers=(workers, 1), seed=(seed, 0))
        config = coerce_config(config)
        models = check_specs(policies, opponents, config)
        if scenario is not None:
            roundabout_env.parallel_env(config=config).reset(seed=seed, options={"scenario": scenario})
        if backend == "ray" and address is not None:
            check_ray_address(address)
        out = output_folder(out)
    with folder_lock(out):  # one run at a time writes into out
        settings = {
            "episodes": episodes,
            "seed": seed,
            "scenario": scenario,
            "config_hash": config.config_hash(),
            "package_version": roundabout_env.__version__,
            "models": models,
        }
        store = RecordFile(
            out / "pairings.jsonl", settings, key=_pairing_key, overwrite=overwrite, key_name="pairing"
        )
        done = store.load()  # a pairing of other settings fails here, before anything is written
        (out / "tournament.json").write_text(json.dumps(settings, indent=2) + "\n")

        wanted = [(a, b) for a in policies for b in opponents]
        pending = [pair for pair in wanted if pair not in done]
        jobs = _jobs(pending, [seed + i for i in range(episodes)], chunk, scenario, config)
        start_time = time.perf_counter()
        finished = imap_ordered(
            run_job,
            jobs,
            workers=workers,
            backend=backend,
            description="tournament" if progress else None,
            address=address,
        )
        for pairing, records in zip(pending, _by_pairing(finished, math.ceil(episodes / chunk))):
            row = summarize(*pairing, records, config.dt)
            done[pairing] = store.append({"row": row, "outcomes": [r["outcome"] for r in records]})
        elapsed = time.perf_counter() - start_time
        rows = [done[pair]["row"] for pair in wanted]
        played = len(pending) * episodes
        results = {
            "settings": settings,
            "policies": policies,
            "opponents": opponents,
            "workers": workers,
            "backend": backend,
            "encounters_played": played,
            "seconds": round(elapsed, 3),
            "encounters_per_second": round(played / elapsed, 3) if played and elapsed > 0 else None,
            "resumed_pairings": len(wanted) - len(pending),
            "columns": list(COLUMNS),
            "timing_columns": list(TIMING_COLUMNS),
            "rows": rows,
        }
        write_tables(results, out)
        return results


def _format(value, key: str) -> str:
    if value is None:
        return "–"
    if key in OUTCOMES:
        return f"{100 * value:.1f}"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def markdown(results: dict) -> str:
    """The results as markdown: a car_0 × car_1 matrix of success / collision / deadlock
    rates, then the full table."""
    rows = {(r["car_0"], r["car_1"]): r for r in results["rows"]}
    opponents = results["opponents"]
    lines = [
        (
            f"Success / collision / deadlock rate [%] over {results['settings']['episodes']} seeded "
            f"encounters per pairing (seeds {results['settings']['seed']}.."
            f"{results['settings']['seed'] + results['settings']['episodes'] - 1}); "
            "rows drive car_0, columns car_1."
        ),
        "",
        "| car_0 \\ car_1 | " + " | ".join(opponents) + " |",
        "|---|" + "---|" * len(opponents),
    ]
    for a in results["policies"]:
        cells = [
            f"{100 * rows[(a, b)]['success']:.1f} / {100 * rows[(a, b)]['collision']:.1f} / "
            f"{100 * rows[(a, b)]['deadlock']:.1f}"
            for b in opponents
        ]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    headers = [
        "car_0",
        "car_1",
        "episodes",
        *(f"{o} %" for o in OUTCOMES),
        "t_obj car_0 [s]",
        "t_obj car_1 [s]",
        "decision car_0 [ms]",
        "decision car_1 [ms]",
    ]
    lines += ["", "| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in results["rows"]:
        lines.append("| " + " | ".join(_format(row[key], key) for key in COLUMNS) + " |")
    lines += [
        "",
        (
            "Times to objective are means over the encounters in which that car reached it; decision times "
            "are wall-clock means per decision (machine-dependent, not reproducible)."
        ),
    ]
    return "\n".join(lines) + "\n"


def heatmap(results: dict, path: Path) -> None:
    """Success rate per pairing as a PNG heatmap (rows car_0, columns car_1)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    rows = {(r["car_0"], r["car_1"]): r for r in results["rows"]}
    policies, opponents = results["policies"], results["opponents"]
    matrix = np.array([[rows[(a, b)]["success"] for b in opponents] for a in policies])
    figure, axes = plt.subplots(
        figsize=(max(4.5, 1.6 + 0.9 * len(opponents)), max(3.0, 1.4 + 0.6 * len(policies))),
        layout="constrained",
    )
    image = axes.imshow(matrix * 100, vmin=0, vmax=100, cmap="viridis")
    axes.set_xticks(range(len(opponents)), opponents, rotation=30, ha="right")
    axes.set_yticks(range(len(policies)), policies)
    axes.set_xlabel("car_1")
    axes.set_ylabel("car_0")
    axes.set_title(f"success rate [%]\n{results['settings']['episodes']} encounters per pairing", fontsize=9)
    for i in range(len(policies)):
        for j in range(len(opponents)):
            axes.text(
                j,
                i,
                f"{100 * matrix[i, j]:.0f}",
                ha="center",
                va="center",
                color="white" if matrix[i, j] < 0.6 else "black",
                fontsize=8,
            )
    figure.colorbar(image, ax=axes, shrink=0.8)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_tables(results: dict, out: Path) -> None:
    """results.csv, results.json, results.md and heatmap.png under ``out``."""
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(COLUMNS))
        writer.writeheader()
        for row in results["rows"]:
            writer.writerow({k: ("" if row[k] is None else row[k]) for k in COLUMNS})
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "results.md").write_text(markdown(results))
    heatmap(results, out / "heatmap.png")
