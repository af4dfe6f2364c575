"""Tournaments: consistent tables, the same outcomes for any worker count and backend, resuming."""

from __future__ import annotations

import csv
import json
import operator

import pytest

from agents.experiments.parallel import imap_ordered
from agents.experiments.tournament import (
    COLUMNS,
    OUTCOME_COLUMNS,
    Job,
    outcome_table,
    run_job,
    run_tournament,
    summarize,
)

POLICIES = "random,level0,gap-acceptance"  # a rule-based driver: the machinery, not the search, is tested
EPISODES = 3  # with chunk=2 each pairing is two jobs of unequal size
# One pytest-xdist worker runs this module, so that it plays the tournament of `serial` once.
pytestmark = pytest.mark.xdist_group("tournament")


def _square(x: int) -> int:
    return x * x


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return out, run_tournament(POLICIES, EPISODES, out, workers=1, chunk=2, seed=7, progress=False)


@pytest.mark.slow
def test_tables_are_written_and_consistent(serial):
    out, results = serial
    rows = results["rows"]
    assert [(r["car_0"], r["car_1"]) for r in rows] == [
        (a, b) for a in POLICIES.split(",") for b in POLICIES.split(",")
    ]
    for row in rows:
        rates = [row[o] for o in ("success", "collision", "off_road", "marking", "deadlock", "timeout")]
        assert row["episodes"] == EPISODES and abs(sum(rates) - 1.0) < 1e-9
        assert row["decision_ms_0"] > 0 and row["decision_ms_1"] > 0  # a time was recorded
    # What the timing columns hold is tested with a fake clock below: tests never compare wall times.
    with open(out / "results.csv") as handle:
        table = list(csv.DictReader(handle))
    assert list(table[0]) == list(COLUMNS) and len(table) == len(rows)
    for line, row in zip(table, rows):
        assert line["car_0"] == row["car_0"] and float(line["success"]) == row["success"]
    saved = json.loads((out / "results.json").read_text())
    assert saved["rows"] == rows and saved["settings"]["episodes"] == EPISODES
    text = (out / "results.md").read_text()
    assert (
        "| car_0 \\ car_1 | random | level0 | gap-acceptance |" in text
        and text.count("\n| gap-acceptance | ") == 4
    )
    assert (out / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (out / "pairings.jsonl").read_text().splitlines()
    assert len(lines) == 9 and all(len(json.loads(line)["outcomes"]) == EPISODES for line in lines)


@pytest.mark.slow
def test_decision_ms_is_the_mean_time_of_every_decision_of_that_car():
    """A car makes one decision per step it is on the road, and decision_ms_c is the time of all
    of car c's decisions over their number (not a mean of per-encounter means)."""
    records = run_job(Job(0, "level1", "random", (7, 8), None, None))
    for record in records:
        for car in (0, 1):
            if record["finish_step"][car] is not None:
                assert record["decisions"][car] == record["finish_step"][car]
        assert max(record["decisions"]) == record["steps"]
    made_up = [
        {
            "outcome": "success",
            "finish_step": [None, None],
            "decisions": [10, 1],
            "decision_seconds": [0.01, 0.002],
        },
        {
            "outcome": "success",
            "finish_step": [None, None],
            "decisions": [30, 1],
            "decision_seconds": [0.09, 0.004],
        },
    ]
    row = summarize("a", "b", made_up, dt=0.25)
    assert (row["decision_ms_0"], row["decision_ms_1"]) == (2.5, 3.0)


@pytest.mark.slow
def test_two_workers_give_the_same_outcome_table(serial, tmp_path):
    _, results = serial
    parallel = run_tournament(POLICIES, EPISODES, tmp_path, workers=2, chunk=2, seed=7, progress=False)
    assert outcome_table(parallel["rows"]) == outcome_table(results["rows"])  # timing columns excluded
    assert set(OUTCOME_COLUMNS).isdisjoint({"decision_ms_0", "decision_ms_1"})


@pytest.fixture
def local_ray():
    """One local Ray for the test (imap_ordered uses an initialised Ray as it is)."""
    ray = pytest.importorskip("ray")
    import logging

    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        logging_level=logging.WARNING,
        log_to_driver=False,
    )
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_backend_gives_the_same_outcome_table(serial, tmp_path, local_ray):
    _, results = serial
    assert list(imap_ordered(operator.neg, range(7), workers=2, backend="ray")) == [-x for x in range(7)]
    on_ray = run_tournament(
        POLICIES, EPISODES, tmp_path, workers=2, chunk=2, seed=7, backend="ray", progress=False
    )
    assert outcome_table(on_ray["rows"]) == outcome_table(results["rows"])


@pytest.mark.slow
def test_resume_keeps_finished_pairings_and_checks_settings(serial, tmp_path):
    _, results = serial
    first = run_tournament("random,level0", EPISODES, tmp_path, workers=1, chunk=2, seed=7, progress=False)
    assert first["resumed_pairings"] == 0 and first["encounters_played"] == 4 * EPISODES
    with open(tmp_path / "pairings.jsonl", "a") as handle:
        handle.write('{"row": {"car_0": "level1", "car_')  # a line cut short by an interrupted run
    with pytest.warns(UserWarning, match="dropped line"):
        resumed = run_tournament(POLICIES, EPISODES, tmp_path, workers=1, chunk=2, seed=7, progress=False)
    assert resumed["resumed_pairings"] == 4 and resumed["encounters_played"] == 5 * EPISODES
    assert outcome_table(resumed["rows"]) == outcome_table(results["rows"])
    entries = [
        json.loads(line) for line in (tmp_path / "pairings.jsonl").read_text().splitlines()
    ]  # the torn line is gone
    assert sorted((e["row"]["car_0"], e["row"]["car_1"]) for e in entries) == sorted(
        (r["car_0"], r["car_1"]) for r in results["rows"]
    )
    again = run_tournament(POLICIES, EPISODES, tmp_path, workers=1, chunk=2, seed=7, progress=False)
    assert again["resumed_pairings"] == 9 and again["encounters_played"] == 0
    with pytest.raises(
        ValueError, match=r"line 1 holds results of another run \(episodes: 3 in the file, 4 now\)"
    ):
        run_tournament(POLICIES, 4, tmp_path, seed=7, progress=False)


def test_unknown_policy_fails_before_any_work(tmp_path):
    out = tmp_path / "t"
    with pytest.raises(
        ValueError,
        match=r"tournament policy 'nobody': unknown policy 'nobody'; known policies: \[.*'level1'.*\]",
    ):
        run_tournament("level0,nobody", 2, out, progress=False)
    assert not out.exists()
    with pytest.raises(FileNotFoundError, match="no stable-baselines3 model file"):
        run_tournament(f"level0,sb3:{tmp_path / 'missing.zip'}", 2, out, progress=False)
    assert not out.exists()


def test_parallel_arguments_are_checked():
    with pytest.raises(ValueError, match="unknown backend 'dask'"):
        list(imap_ordered(_square, [1], backend="dask"))
    with pytest.raises(ValueError, match="address=.* is for backend='ray'"):
        list(imap_ordered(_square, [1], address="auto"))
