"""The paper's closed-loop experiment: seeded encounters, worker-count independence, resume."""

from __future__ import annotations

import json

import pytest

import roundabout_env
from agents.binomial import sign_test_p_value, wilson_interval
from agents.cli import main
from agents.experiments.encounters import (
    load_records,
    markdown_table,
    paired_comparisons,
    run_encounter,
    run_encounters,
    summarise,
)


def test_wilson_interval_brackets_the_rate():
    low, high = wilson_interval(934, 1000)
    assert low < 0.934 < high
    assert high - low == pytest.approx(0.031, abs=0.002)
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)


@pytest.mark.slow
def test_same_encounter_for_every_ego_and_run():
    first = run_encounter(("level1", 5))
    again = run_encounter(("level1", 5))
    other_ego = run_encounter(("level2", 5))

    def outcome_fields(record):  # the decision times are wall-clock
        return {k: v for k, v in record.items() if not k.startswith("decision_")}

    assert outcome_fields(first) == outcome_fields(again)
    assert first["opponent_type"] == other_ego["opponent_type"]  # the opponent comes from the seed


@pytest.mark.slow
def test_results_do_not_depend_on_the_worker_count(tmp_path):
    seeds = [0, 1, 2, 3]
    one = run_encounters("level1", seeds, tmp_path / "one.jsonl", workers=1)
    two = run_encounters("level1", seeds, tmp_path / "two.jsonl", workers=2)
    strip = [{k: v for k, v in r.items() if not k.startswith("decision_")} for r in one]
    assert strip == [{k: v for k, v in r.items() if not k.startswith("decision_")} for r in two]


def test_interrupted_run_resumes_from_its_finished_encounters(tmp_path):
    path = tmp_path / "encounters.jsonl"
    done = run_encounters("level0", [0, 1], path)
    with path.open("a") as sink:
        sink.write('{"seed": 2, "torn')  # a write cut short by an interruption
    with pytest.warns(UserWarning, match="dropped line"):
        records = run_encounters("level0", [0, 1, 2], path)
    assert records[:2] == done
    assert sorted(load_records(path, "level0")) == [0, 1, 2]


def test_summary_and_table_give_the_numbers_a_user_reads():
    """Ten made-up records with known outcomes: the row of the results table is worked out by hand
    (7 of 10: Wilson 95 % interval 39.7–89.2 %; median of 1..10 ms is 5.5 ms)."""
    outcomes = ["success"] * 7 + ["collision", "collision", "timeout"]
    records = [
        {"seed": seed, "outcome": outcome, "interactive": seed < 4, "decision_ms": float(seed + 1)}
        for seed, outcome in enumerate(outcomes)
    ]
    summary = summarise("ego", records)
    assert (summary.encounters, summary.successes, summary.success_rate) == (10, 7, 0.7)
    assert summary.failures == {"collision": 2, "off_road": 0, "marking": 0, "deadlock": 0, "timeout": 1}
    assert summary.interval == pytest.approx((0.3968, 0.8922), abs=1e-4)
    assert summary.interactive == 4 and summary.median_decision_ms == 5.5
    assert (
        markdown_table([summary]).splitlines()[2]
        == "| ego | 10 | 70.0 % | 39.7–89.2 % | 2 | 0 | 0 | 0 | 1 | 40 % | 5.50 |"
    )
    # the N-car table: N first, the ego's own objective share, pooled decision times when recorded
    for seed, record in enumerate(records):
        record["results"] = {"car_0": "objective" if seed < 8 else "collision"}
        record["decision_times_ms"] = [float(seed + 1), 100.0]
    row = markdown_table([summarise("ego", records)], cars=3).splitlines()[2]
    assert (
        row == "| 3 | ego | 10 | 70.0 % | 39.7–89.2 % | 2 | 0 | 0 | 0 | 1 | 40 % | 80.0 % | 55.00 | 100.00 |"
    )
    # interactive counted from the adaptive run's seeds, as reproduce does
    assert summarise("ego", records, interactive_seeds={0, 9, 42}).interactive == 2


def test_summary_of_a_real_run(tmp_path):
    """level1 against the paper's opponent on seeds 0..2 (measured at the default horizon n = 7:
    all three succeed, none interactive for the level-1 ego's own critical states)."""
    records = run_encounters("level1", [0, 1, 2], tmp_path / "e.jsonl")
    assert [r["outcome"] for r in records] == ["success"] * 3
    row = markdown_table([summarise("level1", records)]).splitlines()[2]
    assert row.startswith("| level1 | 3 | 100.0 % | 43.9–100.0 % | 0 | 0 | 0 | 0 | 0 | 0 % | ")


@pytest.mark.slow
def test_reproduce_command_writes_its_tables(tmp_path, capsys):
    assert (
        main(
            [
                "reproduce",
                "--episodes",
                "3",
                "--ego",
                "adaptive,level1",
                "--out",
                str(tmp_path),
                "--skip-fig3",
            ]
        )
        == 0
    )
    results = json.loads((tmp_path / "results.json").read_text())
    assert [row["ego"] for row in results["summaries"]] == ["adaptive", "level1"]
    assert all(row["encounters"] == 3 for row in results["summaries"])
    assert results["config"]["horizon"] == roundabout_env.RoundaboutConfig().horizon
    assert [c["subset"] for c in results["paired"]] == ["all", "vs type-1", "vs type-2"]
    assert "95 % Wilson" in (tmp_path / "results.md").read_text()
    assert "only A" in (tmp_path / "results.md").read_text()
    assert (
        main(["reproduce", "--episodes", "1", "--ego", "nope", "--out", str(tmp_path)]) == 2
    )  # one line: tests/test_trust.py


@pytest.mark.slow
def test_reproduce_without_the_adaptive_ego_pairs_the_first_with_the_others(tmp_path, capsys):
    args = ["reproduce", "--episodes", "2", "--ego", "level0,level1,level2", "--out", str(tmp_path)]
    assert main(args + ["--skip-fig3", "--skip-fig6"]) == 0
    paired = json.loads((tmp_path / "results.json").read_text())["paired"]
    assert [(c["first"], c["second"]) for c in paired if c["subset"] == "all"] == [
        ("level0", "level1"),
        ("level0", "level2"),
    ]


@pytest.mark.slow
def test_reproduce_against_other_opponents_writes_the_versus_table(tmp_path, capsys):
    args = ["reproduce", "--episodes", "2", "--ego", "level0,level1", "--opponent", "gap-acceptance,mixed"]
    assert main(args + ["--out", str(tmp_path), "--skip-fig3", "--skip-fig6"]) == 0
    versus = json.loads((tmp_path / "versus.json").read_text())
    gap = "gap-acceptance:critical_gap=4.0:speed=4.0"  # the canonical spec, every parameter named
    assert [(row["opponent"], row["ego"]) for row in versus["rows"]] == [
        (gap, "level0"),
        (gap, "level1"),
        ("mixed", "level0"),
        ("mixed", "level1"),
    ]
    assert all(row["encounters"] == 2 for row in versus["rows"])
    egos_paired = [c for c in versus["paired"] if c["subset"] != "same ego"]
    assert {(c["first"], c["second"]) for c in egos_paired} == {("level0", "level1")}
    subsets = [c["subset"] for c in egos_paired]  # split by type against the mixed one only
    assert subsets[:2] == [f"all, vs {gap}", "all, vs mixed"]
    assert set(subsets[2:]) <= {"vs type-1, vs mixed", "vs type-2, vs mixed"} and subsets[2:]
    # each ego against mixed, paired with itself against the first opponent on the same encounters
    same_ego = {c["first"]: c for c in versus["paired"] if c["subset"] == "same ego"}
    assert set(same_ego) == {f"level0 vs {gap}", f"level1 vs {gap}"}
    rows = {(row["opponent"], row["ego"]): row for row in versus["rows"]}
    for ego in ("level0", "level1"):
        c = same_ego[f"{ego} vs {gap}"]
        assert c["second"] == f"{ego} vs mixed" and c["encounters"] == 2
        assert c["both"] + c["only_first"] == round(2 * rows[(gap, ego)]["success_rate"])
        assert c["both"] + c["only_second"] == round(2 * rows[("mixed", ego)]["success_rate"])
    assert "only A" in (tmp_path / "versus.md").read_text()


@pytest.mark.slow
def test_reproduce_with_config_overrides_plays_other_encounters(tmp_path, capsys):
    """--config '{"meet_time_window": null}' draws the start distances independently; its
    records carry that config's hash, so they are never mixed with the default's."""
    args = ["reproduce", "--episodes", "2", "--ego", "level1", "--out", str(tmp_path), "--skip-fig3"]
    assert main(args + ["--config", '{"meet_time_window": null}']) == 0
    independent = json.loads((tmp_path / "results.json").read_text())
    assert independent["config"]["meet_time_window"] is None
    assert main(args) == 2  # the default config's run refuses the other config's records
    assert "config_hash" in capsys.readouterr().err
    assert main(args + ["--config", "[1, 2]"]) == 2
    assert main(args + ["--config", '{"horizon": 99}']) == 2
    assert "horizon" in capsys.readouterr().err


def test_sign_test_matches_the_binomial_distribution():
    assert sign_test_p_value(0, 0) == 1.0
    assert sign_test_p_value(5, 5) == 1.0
    assert sign_test_p_value(6, 0) == pytest.approx(2 / 64)
    assert sign_test_p_value(0, 6) == sign_test_p_value(6, 0)
    assert sign_test_p_value(20, 16) == pytest.approx(
        0.6177, abs=1e-4
    )  # scipy.stats.binomtest(20, 36).pvalue


def test_paired_comparison_counts_the_encounters_only_one_side_wins():
    def record(seed, outcome, k):
        return {"seed": seed, "outcome": outcome, "opponent_type": k}

    first = [
        record(0, "success", 1),
        record(1, "success", 2),
        record(2, "collision", 2),
        record(3, "success", 2),
    ]
    second = [
        record(0, "success", 1),
        record(1, "deadlock", 2),
        record(2, "success", 2),
        record(3, "off_road", 2),
        record(9, "success", 1),
    ]
    overall, type1, type2 = paired_comparisons("adaptive", first, "level2", second)
    assert (overall.encounters, overall.both, overall.only_first, overall.only_second) == (4, 1, 2, 1)
    assert (type1.encounters, type1.both) == (1, 1) and (type2.only_first, type2.only_second) == (2, 1)


@pytest.mark.slow
def test_reproduce_keeps_the_records_of_an_ego_spec_with_a_path_in_its_folder(tmp_path, capsys):
    """An ego given as ``sb3:path=...`` writes its records as one file in OUT (its name a slug of the
    spec), not under folders named after the path."""
    from agents.shipped_models import MODELS_DIR

    ego = f"sb3:path={MODELS_DIR / 'ppo_mixed.zip'}"
    assert (
        main(
            [
                "reproduce",
                "--episodes",
                "1",
                "--ego",
                ego,
                "--out",
                str(tmp_path),
                "--skip-fig3",
                "--skip-fig6",
            ]
        )
        == 0
    )
    files = [p for p in tmp_path.rglob("encounters_*") if p.is_file()]
    assert len(files) == 1 and files[0].parent == tmp_path and files[0].suffix == ".jsonl"
    assert len([line for line in files[0].read_text().splitlines() if line.strip()]) >= 1
