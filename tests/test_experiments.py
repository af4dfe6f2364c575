"""The paper's closed-loop experiment: seeded encounters, worker-count independence, resume."""

from __future__ import annotations

import json

import pytest

from agents.experiments import load_records, markdown_table, run_encounter, run_encounters, summarise, wilson_interval
from agents.cli import main


def test_wilson_interval_brackets_the_rate():
    low, high = wilson_interval(934, 1000)
    assert low < 0.934 < high
    assert high - low == pytest.approx(0.031, abs=0.002)
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_same_encounter_for_every_ego_and_run():
    first = run_encounter(("level1", 5))
    again = run_encounter(("level1", 5))
    other_ego = run_encounter(("level2", 5))
    assert {k: v for k, v in first.items() if k != "decision_ms"} == {k: v for k, v in again.items() if k != "decision_ms"}
    assert first["opponent_type"] == other_ego["opponent_type"]  # the opponent comes from the seed


def test_results_do_not_depend_on_the_worker_count(tmp_path):
    seeds = [0, 1, 2, 3]
    one = run_encounters("level1", seeds, tmp_path / "one.jsonl", workers=1)
    two = run_encounters("level1", seeds, tmp_path / "two.jsonl", workers=2)
    strip = [{k: v for k, v in r.items() if k != "decision_ms"} for r in one]
    assert strip == [{k: v for k, v in r.items() if k != "decision_ms"} for r in two]


def test_interrupted_run_resumes_from_its_finished_encounters(tmp_path):
    path = tmp_path / "encounters.jsonl"
    done = run_encounters("level0", [0, 1], path)
    with path.open("a") as sink:
        sink.write('{"seed": 2, "torn')  # a write cut short by an interruption
    with pytest.warns(UserWarning, match="dropped line"):
        records = run_encounters("level0", [0, 1, 2], path)
    assert records[:2] == done
    assert sorted(load_records(path, "level0")) == [0, 1, 2]


def test_summary_and_table(tmp_path):
    records = run_encounters("level1", [0, 1, 2], tmp_path / "e.jsonl")
    summary = summarise("level1", records)
    outcomes = [r["outcome"] for r in records]
    assert summary.encounters == 3
    assert summary.successes == outcomes.count("success")
    assert summary.failures == {failure: outcomes.count(failure) for failure in summary.failures} and "success" not in summary.failures
    assert summary.interactive == sum(r["interactive"] for r in records)
    assert summary.median_decision_ms == pytest.approx(sorted(r["decision_ms"] for r in records)[1])
    table = markdown_table([summary])
    assert "| level1 | 3 |" in table


def test_reproduce_command_writes_its_tables(tmp_path, capsys):
    assert main(["reproduce", "--episodes", "3", "--ego", "adaptive,level1", "--out", str(tmp_path), "--skip-fig3"]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [row["ego"] for row in results] == ["adaptive", "level1"]
    assert all(row["encounters"] == 3 for row in results)
    assert "95 % Wilson" in (tmp_path / "results.md").read_text()
    assert main(["reproduce", "--episodes", "1", "--ego", "nope", "--out", str(tmp_path)]) == 2  # one line: tests/test_trust.py
