"""Continuous traffic: the arrival settings and schedule (roundabout_env/arrivals.py) and the run
of cars arriving, driving and leaving (roundabout_env/traffic.py)."""

from __future__ import annotations

import numpy as np
import pytest

from roundabout_env.arrivals import ArrivalConfig, arrival_schedule, parse_mix
from roundabout_env.core import NO_ACTION
from roundabout_env.traffic import TrafficSim

GAP = (("gap-acceptance", 1.0),)


def run(sim: TrafficSim, seed: int, agent_action: int = 3):
    """Run ``sim`` to its end from ``seed`` (agent cars hard-braking); every step's poses."""
    sim.reset(seed)
    poses = []
    while not sim.done:
        sim.step({row: agent_action for row in sim.agent_rows})
        poses.append(sim.traffic.poses[0].copy())
    return poses


def records(sim: TrafficSim):
    return [
        (v.index, v.arrival, v.entry_arm, v.exit_arm, v.driver, v.entered, v.ended, v.result, v.marking)
        for v in sim.vehicles
    ]


def test_same_seed_same_traffic_and_another_seed_other_traffic():
    arrivals = {"flow": 600.0, "duration": 60.0, "mix": (("gap-acceptance", 0.5), ("random", 0.5))}
    first, again, other = (TrafficSim(arrivals) for _ in range(3))
    poses = run(first, 3)
    np.testing.assert_array_equal(np.array(poses), np.array(run(again, 3)))
    assert records(first) == records(again)
    run(other, 4)
    assert records(other) != records(first)
    entered = [v for v in first.vehicles if v.entered is not None]
    assert len(entered) >= 20 and {v.driver for v in entered} == {"gap-acceptance", "random"}


def test_the_schedule_follows_the_flows_headways_destinations_and_mix():
    fixed = ArrivalConfig(flow=(360.0, 0.0, 720.0, 0.0), headway="fixed", duration=600.0)
    s = arrival_schedule(fixed, 0)
    for arm, flow in ((0, 360.0), (2, 720.0)):
        times = s.time[s.entry_arm == arm]
        np.testing.assert_allclose(np.diff(times), 3600.0 / flow)
        assert len(times) in (int(600 * flow / 3600), int(600 * flow / 3600) + 1)
    assert not np.isin(s.entry_arm, (1, 3)).any()
    assert (s.exit_arm != s.entry_arm).all() and set(s.exit_arm.tolist()) == {0, 1, 2, 3}
    poisson = ArrivalConfig(flow=900.0, duration=3600.0, mix=(("level1", 3.0), ("level2", 1.0)))
    s = arrival_schedule(poisson, 1)
    assert abs(len(s.time) - 3600) < 4 * 60  # 4 σ of a Poisson count of 3600
    assert (np.diff(s.time) >= 0).all()
    assert abs((s.driver == 0).mean() - 0.75) < 0.03
    assert len(set(s.policy_seed.tolist())) == len(s.time)
    table = ((0, 1, 0, 0), (0, 0, 0, 1), (1, 0, 0, 0), (0, 0, 1, 0))
    s = arrival_schedule(ArrivalConfig(flow=600.0, destinations=table), 2)
    for arm, row in enumerate(table):
        assert set(s.exit_arm[s.entry_arm == arm].tolist()) == {int(np.argmax(row))}
    # a vehicle's driver is drawn from its own seed: the first vehicles keep theirs in a longer run
    short, long = (arrival_schedule(ArrivalConfig(flow=600.0, duration=d), 5) for d in (60.0, 600.0))
    n = len(short.time)
    np.testing.assert_array_equal(short.driver, long.driver[:n])
    np.testing.assert_array_equal(short.policy_seed, long.policy_seed[:n])


def test_arrivals_wait_off_the_road_while_it_is_full_or_the_spawn_point_is_occupied():
    sim = TrafficSim({"flow": 1800.0, "duration": 60.0, "capacity": 3, "mix": GAP})
    sim.reset(0)
    alive = []
    while not sim.done:
        sim.step()
        alive.append(int(sim.traffic.active[0].sum()))
    assert max(alive) == 3
    assert max(max(q) for q in sim.queue_history) >= 5
    waited = [v.entered - v.arrival for v in sim.vehicles if v.entered is not None]
    assert max(waited) > 10.0
    for v in sim.vehicles:  # an arrival never enters before it arrives, nor twice
        assert v.entered is None or v.entered >= v.arrival - 1e-9


def test_a_stuck_car_is_removed_after_the_timeout_and_the_standstill_counted():
    arrivals = {
        "flow": (120.0, 0.0, 0.0, 0.0),
        "headway": "fixed",
        "duration": 40.0,
        "mix": (("agent", 1.0),),
    }
    sim = TrafficSim({**arrivals, "stuck_timeout": 10.0})
    run(sim, 0, agent_action=3)  # every car brakes hard and stays where it stopped
    removed = [v for v in sim.vehicles if v.result == "deadlock"]
    assert removed, [v.result for v in sim.vehicles]
    for v in removed:
        # it stopped within a second of entering (4 m/s, braking at 5 m/s²), then waited 10 s
        assert 10.0 <= v.ended - v.entered <= 11.5
    assert sim.deadlock_events >= 1


def test_agent_cars_need_an_action_and_take_it():
    sim = TrafficSim({"flow": 600.0, "duration": 30.0, "mix": (("agent", 1.0),)})
    sim.reset(0)
    while not sim.agent_rows:
        sim.step({})
    with pytest.raises(ValueError, match=r"no action for the agent car in row 0 \(vehicle 0\)"):
        sim.step({})
    sim.step({0: 1})
    assert sim.traffic.last_action[0, 0] == 1
    assert (sim.traffic.last_action[0, ~sim.traffic.active[0]] == NO_ACTION).all()


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("flow", -1.0, r"ArrivalConfig\.flow = -1\.0; allowed a number in \[0\.0, 3600\.0\]"),
        ("flow", 0.0, r"ArrivalConfig\.flow = 0\.0; allowed at least one arm with a flow above 0"),
        ("flow", (1.0, 2.0), r"ArrivalConfig\.flow = \(1\.0, 2\.0\); allowed one number or four"),
        ("headway", "uniform", r"ArrivalConfig\.headway = 'uniform'; allowed one of \('poisson', 'fixed'\)"),
        ("destinations", ((1, 1, 1, 1),) * 4, r"0 on the diagonal \(row 0"),
        ("duration", 0.0, r"ArrivalConfig\.duration = 0\.0; allowed a number in \(0\.0, 21600\.0\]"),
        ("mix", (("level1", 0.0),), r"ArrivalConfig\.mix share = 0\.0"),
        ("mix", (("level1", 1.0), ("level1", 2.0)), r"each policy name once"),
        ("capacity", 33, r"ArrivalConfig\.capacity = 33; allowed an int in \[1, 32\]"),
        ("stuck_timeout", -5.0, r"ArrivalConfig\.stuck_timeout = -5\.0"),
    ],
)
def test_bad_arrival_settings_are_refused_naming_field_value_and_what_is_allowed(field, value, message):
    with pytest.raises(ValueError, match=message):
        ArrivalConfig(**{field: value})


def test_settings_that_do_not_fit_the_road_or_drivers_are_refused():
    with pytest.raises(
        ValueError, match=r"spawn_distance = 26\.0; allowed at most arm_length − czone_length = 25 m"
    ):
        TrafficSim({"spawn_distance": 26.0, "mix": GAP})
    with pytest.raises(ValueError, match=r"continuous traffic sets n_cars itself"):
        TrafficSim({"mix": GAP}, config={"n_cars": 4})
    with pytest.raises(ValueError, match=r"unknown policy 'nosuch'"):
        TrafficSim({"mix": (("nosuch", 1.0),)})


def test_a_mix_is_parsed_from_the_command_line_form():
    assert parse_mix("level1=0.4,level2=0.3, adaptive=0.2,gap-acceptance=0.1") == (
        ("level1", 0.4),
        ("level2", 0.3),
        ("adaptive", 0.2),
        ("gap-acceptance", 0.1),
    )
    assert parse_mix("quantal:k=2=0.5,level1") == (("quantal:k=2", 0.5), ("level1", 1.0))
    with pytest.raises(ValueError, match=r"mix item 'level1=x'"):
        parse_mix("level1=x")


def test_a_new_car_in_a_row_resets_only_that_row_of_the_adaptive_beliefs():
    from agents.registry import make_driver
    from roundabout_env import RoundaboutConfig

    driver = make_driver("adaptive")
    driver.bind(1, RoundaboutConfig(n_cars=4))
    state = driver._adaptive
    state.beliefs[0] = 0.9
    state.decided[0] = True
    driver.reset_car(0, 2, seed=7)
    assert (state.beliefs[0, 2] == 0.5).all() and (state.beliefs[0, :, 2] == 0.5).all()
    assert state.beliefs[0, 0, 1] == 0.9 and state.beliefs[0, 3, 1] == 0.9
    assert not state.decided[0, 2] and state.decided[0, 0]


def test_the_traffic_command_writes_its_measures_resumes_and_refuses_other_settings(tmp_path, capsys):
    import csv
    import json

    from agents.cli import main

    out = tmp_path / "traffic"
    argv = ["traffic", "--flow", "200,500", "--minutes", "1", "--mix", "gap-acceptance", "--out", str(out)]
    assert main([*argv, "--no-progress-bar"]) == 0
    for name in (
        "results.md",
        "results.csv",
        "traffic.png",
        "runs.jsonl",
        "vehicles_200.csv",
        "vehicles_500.csv",
    ):
        assert (out / name).exists(), name
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert [r["flow"] for r in records] == [200.0, 500.0]
    for record in records:
        rows = list(csv.DictReader(open(out / f"vehicles_{record['flow']:g}.csv")))
        assert len(rows) == record["arrived"]
        reached = sum(row["result"] == "objective" for row in rows)
        assert record["objective"] == reached and record["throughput_veh_h"] == pytest.approx(reached * 60)
        assert record["entered"] == sum(row["entered"] != "" for row in rows)
        assert record["settings"]["mix"] == [["gap-acceptance", 1.0]]
    assert records[1]["queue_mean"] > records[0]["queue_mean"]
    capsys.readouterr()
    before = (out / "runs.jsonl").read_text()
    assert main([*argv, "--no-progress-bar"]) == 0  # both flows kept: nothing run again
    assert (out / "runs.jsonl").read_text() == before
    assert main([*argv[:-2], "--seed", "1", "--out", str(out), "--no-progress-bar"]) == 2
    assert "holds results of another run (seed: 0 in the file, 1 now)" in capsys.readouterr().err
    assert main(["traffic", "--mix", "nosuch=1", "--out", str(tmp_path / "x")]) == 2
    assert "unknown policy 'nosuch'" in capsys.readouterr().err


def test_the_traffic_command_drives_on_the_road_its_config_gives(tmp_path, capsys):
    import csv
    import json

    from agents.cli import main
    from agents.experiments.traffic_runs import run_settings
    from roundabout_env.arrivals import coerce_arrivals
    from roundabout_env.traffic import road_config

    argv = ["traffic", "--flow", "300", "--minutes", "1", "--mix", "level0", "--no-progress-bar"]
    runs = {}
    for name, config in (("default", None), ("short", '{"horizon": 3}')):
        out = tmp_path / name
        assert main([*argv, "--out", str(out), *(["--config", config] if config else [])]) == 0
        runs[name] = json.loads((out / "runs.jsonl").read_text())
        arrivals = coerce_arrivals({"flow": 300.0, "duration": 60.0, "mix": (("level0", 1.0),)})
        road = road_config(json.loads(config) if config else None, arrivals)
        assert runs[name]["settings"] == run_settings(arrivals, 0, road)
        rows = list(csv.DictReader(open(out / "vehicles_300.csv")))
        runs[name]["times"] = [
            float(r["ended"]) - float(r["entered"]) for r in rows if r["result"] == "objective"
        ]
    assert runs["short"]["settings"]["config_hash"] != runs["default"]["settings"]["config_hash"]
    assert runs["short"]["times"] != runs["default"]["times"]  # the drivers planned 3 steps ahead, not 7
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "default"), "--config", '{"horizon": 4}']) == 2
    assert "holds results of another run (config_hash:" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "x"), "--config", '{"n_cars": 3}']) == 2
    assert "sets n_cars itself" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "x"), "--config", "[1]"]) == 2
    assert "--config must be a JSON object of RoundaboutConfig fields" in capsys.readouterr().err


def test_the_hcm_single_lane_capacity_is_the_sixth_editions_form():
    from agents.experiments.capacity import hcm_capacity

    assert hcm_capacity(0.0) == pytest.approx(1380.0)
    assert hcm_capacity(1000.0) == pytest.approx(1380.0 * np.exp(-1.02))  # 498 pc/h
    assert np.all(np.diff(hcm_capacity(np.arange(0.0, 2000.0, 100.0))) < 0)


def test_entry_capacity_falls_as_the_circulating_flow_in_front_of_it_grows(tmp_path, capsys):
    import json

    from agents.cli import main

    out = tmp_path / "capacity"
    argv = ["capacity", "--conflicting", "0,400", "--minutes", "2", "--warmup", "30", "--out", str(out)]
    assert main([*argv, "--no-progress-bar"]) == 0
    free, opposed = [json.loads(line) for line in (out / "capacity.jsonl").read_text().splitlines()]
    assert free["circulating_veh_h"] == 0.0  # the east cars' own joining is not counted
    assert free["entry_veh_h"] > 600.0 and free["saturated_pct"] == 100.0
    assert opposed["circulating_veh_h"] > 300.0
    assert opposed["entry_veh_h"] < free["entry_veh_h"] - 200.0
    assert opposed["hcm_veh_h"] == pytest.approx(1380.0 * np.exp(-1.02e-3 * opposed["circulating_veh_h"]))
    assert (out / "capacity.png").exists() and "entry capacity" in (out / "results.md").read_text()
    capsys.readouterr()
    assert main([*argv, "--no-progress-bar"]) == 0  # resumed: both points kept
    assert len((out / "capacity.jsonl").read_text().splitlines()) == 2
