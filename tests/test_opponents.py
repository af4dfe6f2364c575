"""The opponents that are not level-k (agents/drivers): quantal, noisy, switching and
gap-acceptance drivers; opponent specs; the Fig. 6 scenario; records kept apart per opponent."""

from __future__ import annotations

import math

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.gap_acceptance import YIELD_RECORD, GapAcceptanceDriver, GapAcceptancePolicy
from agents.drivers.quantal import QuantalLevelKPolicy
from agents.drivers.switching import SwitchingPolicy, szones_overlap
from agents.experiments.encounters import belief_crossings, encounter_settings, run_encounters
from agents.experiments.opponents import canonical_spec, parse_opponents
from agents.experiments.records import StaleResultsError
from agents.policy import empty_traffic
from agents.policy_specs import parse_spec
from roundabout_env import RoundaboutConfig
from roundabout_env.routes import merge_angle
from roundabout_env.scenarios import entry_pose
from roundabout_env.seeds import encounter_seeds


@pytest.fixture(scope="module")
def env():
    return roundabout_env.parallel_env()


def encounter_states(env, seeds, every=2):
    """car_1's (observation, info) along real encounters (level-1 car_0 against level-2 car_1)."""
    states = []
    for seed in seeds:
        observations, infos = env.reset(seed=seed)
        drivers = {"car_0": make_policy("level1"), "car_1": make_policy("level2")}
        for agent, policy_seed in zip(("car_0", "car_1"), encounter_seeds(seed).policies):
            drivers[agent].reset(agent, env.config, seed=policy_seed)
        while env.agents:
            if "car_1" in env.agents and env.step_count % every == 0:
                states.append((observations["car_1"], infos["car_1"]))
            actions = {agent: drivers[agent].act(observations[agent], infos[agent]) for agent in env.agents}
            observations, _, _, _, infos = env.step(actions)
    return states


# -- quantal ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_quantal_at_a_tiny_temperature_is_exact_level_k(env):
    states = encounter_states(env, range(4))
    assert len(states) > 60
    for k in (1, 2):
        quantal, exact = QuantalLevelKPolicy(k=k, temperature=1e-9), make_policy(f"level{k}")
        quantal.reset("car_1", env.config, seed=3)
        exact.reset("car_1", env.config)
        for observation, info in states:
            assert quantal.act(observation, info) == exact.act(observation, info)


@pytest.mark.slow
def test_quantal_at_a_large_temperature_is_uniform_over_its_choices(env):
    states = encounter_states(env, range(3), every=3)
    policy = QuantalLevelKPolicy(k=1, temperature=1e9)
    policy.reset("car_1", env.config, seed=11)
    # the state with the most different choices (actions of bit-identical Q are one choice)
    best = None
    for observation, info in states:
        policy.act(observation, info)
        choices = np.flatnonzero(policy.probabilities > 0)
        if best is None or len(choices) > len(best[2]):
            best = (observation, info, choices)
    observation, info, choices = best
    assert len(choices) >= 4
    draws = 3000
    counts = np.bincount([policy.act(observation, info) for _ in range(draws)], minlength=6)
    assert counts.sum() == counts[choices].sum()  # never a tied duplicate
    assert np.allclose(counts[choices] / draws, 1 / len(choices), atol=0.03), counts
    sharp = QuantalLevelKPolicy(k=1, temperature=1.0)
    sharp.reset("car_1", env.config, seed=11)
    sharp.act(observation, info)
    assert sharp.probabilities.max() > 0.5  # τ = 1 is sharp


@pytest.mark.slow
def test_quantal_and_noisy_same_seed_same_actions(env):
    for name, kwargs in (("quantal", {"k": 2, "temperature": 5.0}), ("noisy", {"k": 1, "epsilon": 0.3})):
        runs = [
            run_episode(
                env, {"car_0": make_policy("level1"), "car_1": make_policy(name, **kwargs)}, seed=seed
            )
            for seed in (5, 5, 6)
        ]
        assert runs[0].actions == runs[1].actions, name
        assert runs[0].actions["car_1"][:20] != runs[2].actions["car_1"][:20], name


def test_noisy_at_zero_epsilon_is_level_k_and_at_one_always_random(env):
    exact = run_episode(env, {"car_0": make_policy("level2"), "car_1": make_policy("level1")}, seed=3)
    noisy = make_policy("noisy", k=1, epsilon=0.0)
    same = run_episode(env, {"car_0": make_policy("level2"), "car_1": noisy}, seed=3)
    assert same.actions == exact.actions and not any(noisy.noisy_steps)
    always = make_policy("noisy", k=1, epsilon=1.0)
    run_episode(env, {"car_0": make_policy("level2"), "car_1": always}, seed=3)
    assert always.noisy_steps and all(always.noisy_steps)


# -- switching -------------------------------------------------------------------------------


def test_switching_at_a_time_drives_type_2_then_type_1(env):
    driver = make_policy("switching", at=2.0)
    result = run_episode(env, {"car_0": make_policy("adaptive"), "car_1": driver}, seed=1)
    switch = int(round(2.0 / env.config.dt))
    assert driver.switch_step == switch
    assert driver.levels[:switch] == [2] * switch
    assert set(driver.levels[switch:]) == {1} and len(driver.levels) == len(result.actions["car_1"])


def test_switching_when_close_switches_at_the_first_szone_overlap(env, place, placed_env):
    cfg = env.config
    # s-zones 8 m long: two cars 7 m apart in line overlap, 9 m apart do not
    for gap, overlaps in ((7.0, True), (9.0, False)):
        env_, observations, infos = placed_env(
            [place.entry(0, 10.0, 2.0), place.entry(0, 10.0 + gap, 2.0)], [(0, 2), (0, 3)]
        )
        assert szones_overlap(infos["car_1"]["state"], make_zones(cfg)) == overlaps
        driver = SwitchingPolicy(when="close")
        driver.reset("car_1", cfg)
        driver.act(observations["car_1"], infos["car_1"])
        assert driver.switch_step == (0 if overlaps else None)
        assert driver.levels == [1 if overlaps else 2]


def make_zones(cfg):
    return np.array([cfg.czone_length / 2, cfg.czone_width / 2, cfg.szone_length / 2, cfg.szone_width / 2])


@pytest.mark.slow
def test_fig6_scenario_tells_the_papers_story(env):
    from agents.experiments.fig6 import FIG6_OPTIONS, fig6_story, play

    result, driver = play(FIG6_OPTIONS, env=env)
    story = fig6_story(result, driver)
    assert story is not None, (result.outcome, driver.switch_step)
    beliefs = result.beliefs["car_0"]
    assert max(beliefs[: story["switch_step"] + 1]) > 0.5 > min(beliefs[story["switch_step"] + 1 :])
    assert belief_crossings(beliefs) >= 1
    type2, _ = play(FIG6_OPTIONS, "level2", env=env)
    assert min(type2.beliefs["car_0"][1:]) >= 0.5  # against a real type-2 the belief never falls


# -- gap acceptance --------------------------------------------------------------------------


def ring_angle(state_row) -> float:
    return math.atan2(state_row[1], state_row[0])


def test_gap_acceptance_waits_for_a_circulating_car_inside_the_gap(env, cfg, place, placed_env):
    # car_0 circulates 62.6° (13.4 m) upstream of car_1's conflict point at 5 m/s: 2.7 s < 4 s
    env_, observations, infos = placed_env(
        [place.ring(math.radians(-30.0), speed=5.0), place.entry(0, 6.0, 3.0)], [(3, 1), (0, 2)]
    )
    gap, circulating = GapAcceptancePolicy(), make_policy("level0")
    gap.reset("car_1", cfg)
    circulating.reset("car_0", cfg)
    conflict = merge_angle(cfg)
    stop_radius = cfg.outer_radius + cfg.czone_length / 2
    passed = False
    for _ in range(40):
        actions = {"car_1": gap.act(observations["car_1"], infos["car_1"])}
        if "car_0" in env_.agents:
            actions["car_0"] = circulating.act(observations["car_0"], infos["car_0"])
        observations, _, _, _, infos = env_.step(actions)
        state = env_.state_array
        past = (ring_angle(state[0]) - conflict) % (2 * math.pi)
        passed = passed or (not env_.active[0]) or (0.3 < past < math.pi)
        if not passed:
            assert math.hypot(*state[1][:2]) > stop_radius - 0.5, "entered in front of the circulating car"
    assert gap.yielding[0] and passed
    assert not gap.yielding[-1]  # once the car is past, the gap is accepted


def test_gap_acceptance_goes_when_the_circulating_car_is_outside_the_gap(env, cfg, place, placed_env):
    # car_0 circulates 172.6° (36.9 m) upstream at 5 m/s: 7.4 s >= 4 s
    env_, observations, infos = placed_env(
        [place.ring(math.radians(-140.0), speed=5.0), place.entry(0, 6.0, 3.0)], [(2, 1), (0, 2)]
    )
    gap = GapAcceptancePolicy()
    gap.reset("car_1", cfg)
    entered = None
    for step in range(20):
        actions = {"car_1": gap.act(observations["car_1"], infos["car_1"]), "car_0": 0}
        observations, _, _, _, infos = env_.step(actions)
        if math.hypot(*env_.state_array[1][:2]) < cfg.outer_radius:
            entered = step
            break
    assert not any(gap.yielding)
    assert entered is not None


def test_gap_acceptance_with_a_shorter_critical_gap_goes_in_front(env, cfg, place, placed_env):
    env_, observations, infos = placed_env(
        [place.ring(math.radians(-30.0), speed=5.0), place.entry(0, 6.0, 3.0)], [(3, 1), (0, 2)]
    )
    brave = GapAcceptancePolicy(critical_gap=2.0)
    brave.reset("car_1", cfg)
    brave.act(observations["car_1"], infos["car_1"])
    assert brave.yielding == [False]


def test_gap_acceptance_records_every_decision_and_names_a_car_without_a_route(cfg):
    driver, traffic = GapAcceptanceDriver(), empty_traffic(cfg)
    driver.bind(1, cfg)
    driver.reset(0, (None, None))
    traffic.poses[0, 1] = entry_pose(cfg, 0, 20.0, 3.0)
    traffic.entry_arm[0], traffic.exit_arm[0] = (1, 0), (3, 2)
    traffic.active[0, 1] = True
    mask, out = np.array([[False, True]]), np.full((1, 2), -1, dtype=np.int64)
    for _ in range(2 * YIELD_RECORD + 1):  # past the record's first size twice: it grows
        driver.act(traffic, mask, out)
    assert driver.view_attribute("yielding", 0, 1) == [False] * (
        2 * YIELD_RECORD + 1
    )  # alone: no gap to refuse
    assert out[0, 1] in range(cfg.n_actions) and driver.view_attribute("yielding", 0, 0) == []
    driver.reset_car(0, 1, None)
    assert driver.view_attribute("yielding", 0, 1) == []
    with pytest.raises(AttributeError, match="beliefs"):
        driver.view_attribute("beliefs", 0, 1)
    traffic.exit_arm[0, 1] = 0  # entry arm 0 and exit arm 0: no route
    with pytest.raises(ValueError, match=r"car 1 of copy 0 has \(entry arm, exit arm\) = \(0, 0\)"):
        driver.act(traffic, mask, out)


@pytest.mark.slow
def test_gap_acceptance_drives_whole_encounters(env):
    outcomes = [
        run_episode(env, {"car_0": make_policy("level1"), "car_1": GapAcceptancePolicy()}, seed=seed).results[
            "car_1"
        ]
        for seed in range(8)
    ]
    assert outcomes.count("objective") >= 7, outcomes


# -- parameters, specs, records --------------------------------------------------------------


@pytest.mark.parametrize(
    "name, kwargs, message",
    [
        ("quantal", {"k": -1}, "k=-1"),
        ("quantal", {"k": 1.5}, "k=1.5"),
        ("quantal", {"temperature": 0.0}, r"temperature must be a number > 0, got temperature=0.0"),
        ("quantal", {"temperature": -2}, "temperature=-2"),
        ("quantal", {"temperature": float("nan")}, "temperature=nan"),
        ("noisy", {"epsilon": 1.5}, r"epsilon must be a number in \[0, 1\], got epsilon=1.5"),
        ("noisy", {"epsilon": -0.1}, "epsilon=-0.1"),
        ("noisy", {"k": "2"}, "k='2'"),
        ("switching", {"when": "far"}, r"when must be one of 'close' .*got when='far'"),
        ("switching", {"at": -1.0}, r"at must be a time in seconds >= 0, got at=-1.0"),
        ("switching", {"at": 2.0, "when": "close"}, "not both"),
        ("switching", {"first": 1, "then": 1}, "must be different levels"),
        ("switching", {"first": -2}, "first=-2"),
        (
            "gap-acceptance",
            {"critical_gap": 0},
            r"critical_gap must be a time in seconds > 0, got critical_gap=0",
        ),
        ("gap-acceptance", {"critical_gap": -4.0}, "critical_gap=-4.0"),
        ("gap-acceptance", {"speed": 0}, "speed=0"),
    ],
)
def test_bad_parameters_are_named(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_policy(name, **kwargs)


def test_unknown_parameter_and_speed_above_v_max(cfg):
    with pytest.raises(TypeError, match="temprature"):
        make_policy("quantal", temprature=1.0)
    fast = GapAcceptancePolicy(speed=cfg.v_max + 1)
    with pytest.raises(ValueError, match="v_max"):
        fast.reset("car_1", cfg)


def test_specs():
    assert parse_spec("quantal:k=2:temperature=0.5") == ("quantal", {"k": 2, "temperature": 0.5})
    assert parse_spec("switching:when=close") == ("switching", {"when": "close"})
    assert canonical_spec("quantal:k=2") == "quantal:k=2:temperature=1.0"
    assert canonical_spec("mixed") == "mixed"
    assert make_policy("noisy:k=2:epsilon=0.2").params == {"k": 2, "epsilon": 0.2}
    for bad, message in (
        ("quantal:k", "not key=value"),
        ("quantal:k=1:k=2", "twice"),
        ("nobody", "unknown policy"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_opponents(bad)
    with pytest.raises(ValueError, match="twice"):
        parse_opponents("quantal,quantal:k=1:temperature=1")
    with pytest.raises(ValueError, match="temperature"):
        parse_opponents("quantal:temperature=0")


def test_records_of_other_opponents_are_never_mixed(tmp_path):
    assert encounter_settings("level1")["opponent"] == "mixed"  # today's records unchanged
    path = tmp_path / "encounters.jsonl"
    first = run_encounters("level1", [0, 1], path, opponent="gap-acceptance")
    assert [r["seed"] for r in first] == [0, 1]
    assert run_encounters("level1", [0, 1], path, opponent="gap-acceptance") == first  # resumed
    for other in ("gap-acceptance:critical_gap=3", "mixed"):
        with pytest.raises(StaleResultsError, match="opponent"):
            run_encounters("level1", [0, 1], path, opponent=other)


def test_belief_crossings():
    assert belief_crossings([0.5, 0.8, 0.92]) == 0
    assert belief_crossings([0.5, 0.2, 0.5, 0.8, 0.32]) == 2
    assert belief_crossings([0.5, 0.5]) == 0


@pytest.mark.slow
def test_tournament_takes_the_new_names(tmp_path):
    from agents.experiments.tournament import check_specs, run_tournament

    check_specs(["quantal:k=2", "noisy", "switching:at=1.5", "gap-acceptance"], [], RoundaboutConfig())
    with pytest.raises(ValueError, match="epsilon=2"):
        check_specs([], ["noisy:epsilon=2"], RoundaboutConfig())
    results = run_tournament("level1", 2, tmp_path, opponents="gap-acceptance,quantal:k=2", progress=False)
    assert {row["car_1"] for row in results["rows"]} == {"gap-acceptance", "quantal:k=2"}
