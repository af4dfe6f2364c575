"""The level-k and adaptive drivers among N cars (docs/traffic_core.md, "What the drivers do with it").

The brute force here scores the ego's every action sequence with the traffic core's own
transition and reward (:func:`roundabout_env.core.step`, :func:`roundabout_env.core.stage_rewards`),
the other cars driving their predicted sequences (or held still), so it shares no code with the
search but the features.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import roundabout_env
from agents import make_policy, run_episode
from agents.drivers.adaptive import AdaptivePolicy, nearest_type
from agents.drivers.branch_and_bound import NodeCache, search, search_against
from agents.drivers.level_k import GameSnapshot
from agents.experiments.encounters import run_encounter
from roundabout_env import RoundaboutConfig, core
from roundabout_env.model import shared_model

N3 = RoundaboutConfig(n_cars=3, horizon=3)


def brute_force(model, info, ego: int, other_sequences: dict[int, tuple[int, ...] | None]):
    """(best value, smallest best sequence index) over all of ego's sequences, each scored by the
    traffic core with the other cars driving ``other_sequences`` (None: held still, v = 0 and
    maintain; cars not in the dict are off the road)."""
    cfg = model.config
    n, n_cars = cfg.horizon, len(info["state"])
    poses = np.array(info["state"], dtype=np.float64)
    for j, sequence in other_sequences.items():
        if sequence is None:
            poses[j, 3] = 0.0
    arms = list(zip(info["entry_arm"].tolist(), info["exit_arm"].tolist()))
    start = core.start_traffic(model, poses, arms)
    start = start._replace(
        route_index=info["route_index"].copy(),
        active=np.array([j == ego or j in other_sequences for j in range(n_cars)]),
    )
    best_value, best_index = -np.inf, -1
    for index, sequence in enumerate(itertools.product(range(cfg.n_actions), repeat=n)):
        traffic, value, weight = start, 0.0, 1.0
        for depth in range(n):
            actions = np.full(n_cars, core.NO_ACTION, dtype=np.int64)
            actions[ego] = sequence[depth]
            for j, other in other_sequences.items():
                actions[j] = 0 if other is None else other[depth]
            traffic, phi, _ = core.step(traffic, actions, model)
            reward = core.stage_rewards(phi, model.weights)[ego]
            value = weight * reward if depth == 0 else value + weight * reward
            weight *= cfg.discount
        if value > best_value:
            best_value, best_index = value, index
    return best_value, best_index


def encounter_infos(config: RoundaboutConfig, seed: int, every: int = 6, drivers: str = "level1"):
    """Every ``every``-th info dict of car_0 along an encounter of ``config.n_cars`` level-k cars."""
    env = roundabout_env.parallel_env(config=config)
    policies = {agent: make_policy(drivers) for agent in env.possible_agents}
    observations, infos = env.reset(seed=seed)
    for agent, policy_seed in zip(
        env.possible_agents, roundabout_env.encounter_seeds(seed, config.n_cars).policies
    ):
        policies[agent].reset(agent, config, policy_seed)
    seen, step = [], 0
    while env.agents:
        if step % every == 0 and "car_0" in infos:
            seen.append(infos["car_0"])
        actions = {agent: policies[agent].act(observations[agent], infos[agent]) for agent in env.agents}
        observations, _, _, _, infos = env.step(actions)
        step += 1
    return seen


def check_against_brute_force(model, info, game, ego: int) -> tuple[int, int]:
    """Assert ego's level-0/1/2 responses equal the brute force; return how many of them the
    other cars changed (against driving alone), and how many needed every other car (leaving out
    any one of them changes the best value)."""
    changed, needed_all = 0, 0
    for k in (0, 1, 2):
        sequences = {j: (None if k == 0 else game.level_sequence(j, k - 1)) for j in game.others(ego)}
        value, index = brute_force(model, info, ego, sequences)
        assert game.best_response(ego, game.predictions(ego, k)) == (
            index,
            value,
        )  # bit for bit, same tie-break
        assert game.level_leaf(ego, k) == index
        changed += brute_force(model, info, ego, {})[0] != value
        if len(sequences) >= 2:
            without = [
                brute_force(model, info, ego, {j: s for j, s in sequences.items() if j != left})[0]
                for left in sequences
            ]
            needed_all += all(v != value for v in without)
    return changed, needed_all


@pytest.mark.slow
@pytest.mark.parametrize("exhaustive", [False, True])
def test_level_k_among_three_cars_equals_a_brute_force_with_the_others_fixed(exhaustive):
    model = shared_model(N3)
    checked, changed = 0, 0
    for seed in (0, 3):
        for info in encounter_infos(N3, seed):
            game = GameSnapshot(model, info, exhaustive=exhaustive)
            for ego in np.flatnonzero(info["active"]):
                changed += check_against_brute_force(model, info, game, int(ego))[0]
                checked += 3
    assert checked >= 60
    assert changed >= 5  # the other cars changed the best value: the pair terms were tested


def test_level_k_among_three_hand_placed_cars_on_the_ring():
    """Three cars 8.5 m apart on the ring (car_0 at 3 m/s behind car_1 at 1 m/s behind car_2 at
    rest): car_1's level-1 and level-2 responses depend on both the others at once (found by
    trying gaps and speeds; the encounters at n = 3 hold no such state)."""
    config = RoundaboutConfig(n_cars=3, horizon=3)
    env = roundabout_env.parallel_env(config=config)
    radius = 12.25
    angles = (0.25 - 8.5 / radius, 0.25, 0.25 + 8.5 / radius)  # counter-clockwise
    state = [
        [radius * np.cos(a), radius * np.sin(a), a + np.pi / 2, v] for a, v in zip(angles, (3.0, 1.0, 0.0))
    ]
    _, infos = env.reset(options={"initial_state": state, "routes": [(3, 2), (0, 2), (0, 3)]})
    model = shared_model(config)
    for exhaustive in (False, True):
        game = GameSnapshot(model, infos["car_0"], exhaustive=exhaustive)
        needed = [check_against_brute_force(model, infos["car_0"], game, ego)[1] for ego in (0, 1, 2)]
        assert needed[1] == 2


def test_level0_holds_every_other_car_still():
    model = shared_model(N3)
    info = encounter_infos(N3, 0)[2]
    game = GameSnapshot(model, info)
    predictions = game.predictions(0, 0)
    assert sorted(predictions) == [1, 2]
    for j, trajectory in predictions.items():
        np.testing.assert_array_equal(trajectory, np.repeat(np.asarray(info["state"])[j][None], 3, axis=0))


def test_a_car_off_the_road_is_left_out_of_every_prediction():
    model = shared_model(N3)
    info = dict(encounter_infos(N3, 0)[2])
    info["active"] = np.array([True, True, False])
    game = GameSnapshot(model, info)
    assert game.others(0) == [1]
    assert sorted(game.predictions(0, 1)) == [1]
    assert (
        game.best_response(0, game.predictions(0, 1))
        == brute_force(model, info, 0, {1: game.level_sequence(1, 0)})[::-1]
    )


def test_search_against_one_row_is_the_two_car_search_and_absent_rows_are_ignored():
    config = RoundaboutConfig()
    model = shared_model(config)
    info = encounter_infos(config, 1, every=5)[3]
    game = GameSnapshot(model, info)
    trajectory = game.level_trajectory(1, 0)
    problem = game.car_problem(0)
    searched = game.search_model
    for per_first in (False, True):
        old = search(searched, problem, NodeCache(6, 7).nodes, trajectory, True, per_first)
        far = np.full_like(trajectory, 1e3)
        rows = np.stack([trajectory, far])
        cache = NodeCache(6, 7)
        new = search_against(searched, problem, cache.nodes, rows, np.array([True, False]), per_first)
        for a, b in zip(old, new):
            np.testing.assert_array_equal(a, b)
        # a second search of the car on the same cache reads the first one's bounds: as a fresh one
        assert (cache.rest_stamp == cache.generation).sum() > 100
        still = game.stationary_trajectory(1)
        fresh = search(searched, problem, NodeCache(6, 7).nodes, still, True, per_first)
        shared = search_against(searched, problem, cache.nodes, still[None], np.array([True]), per_first)
        for a, b in zip(fresh, shared):
            np.testing.assert_array_equal(a, b)
    # the dict form of a two-car snapshot is the single-array form
    assert game.best_response(0, {1: trajectory}) == game.best_response(0, trajectory)


class _Watched(AdaptivePolicy):
    """The adaptive controller, keeping the type-1/type-2 first actions of every decision (the
    other cars' at its critical states, as its driver keeps them for the next belief update)."""

    def act(self, observation, info):
        action = super().act(observation, info)
        pending = self.driver._adaptive.pending[0, int(self.agent_index)]
        self.pending_log.append({j: tuple(map(int, p)) for j, p in enumerate(pending) if p[0] >= 0})
        return action

    def reset(self, agent, config, seed=None):
        super().reset(agent, config, seed)
        self.agent_index = int(agent.split("_")[1])
        self.pending_log = []


@pytest.mark.slow
def test_adaptive_keeps_one_belief_per_other_car_updated_only_at_its_critical_states():
    config = RoundaboutConfig(n_cars=4)
    env = roundabout_env.parallel_env(config=config)
    updates = 0
    for seed in range(3):
        ego = _Watched()
        policies = {"car_0": ego, **{a: make_policy("mixed") for a in env.possible_agents[1:]}}
        result = run_episode(env, policies, seed=seed)
        decisions = len(result.actions["car_0"])
        assert sorted(ego.car_beliefs) == ["car_1", "car_2", "car_3"]
        assert result.car_beliefs["car_0"] == ego.car_beliefs
        for index, agent in ((1, "car_1"), (2, "car_2"), (3, "car_3")):
            history, flags = ego.car_beliefs[agent], ego.car_critical[agent]
            assert len(history) == len(flags) == decisions and history[0] == 0.5
            for t in range(1, decisions):
                pending = ego.pending_log[t - 1].get(index)
                assert (pending is not None) == flags[t - 1]
                expected = history[t - 1]
                if pending is not None and t - 1 < len(result.actions[agent]):
                    eta = nearest_type(result.actions[agent][t - 1], *pending, shared_model(config).controls)
                    if eta is not None:
                        expected = 0.4 * history[t - 1] + 0.6 * (eta == 2)
                assert history[t] == pytest.approx(expected, abs=1e-12)
                updates += history[t] != history[t - 1]
        assert ego.critical == [
            any(ego.car_critical[a][t] for a in ego.car_critical) for t in range(decisions)
        ]
    assert updates >= 3  # beliefs did move, so the rule above was exercised


@pytest.mark.slow
def test_n_car_encounters_are_deterministic_for_a_seed():
    config = RoundaboutConfig(n_cars=3)

    def outcome_fields(record):
        return {k: v for k, v in record.items() if not k.startswith("decision_")}

    first = run_encounter(("adaptive", 4, config))
    assert outcome_fields(first) == outcome_fields(run_encounter(("adaptive", 4, config)))
    assert isinstance(first["opponent_type"], list) and len(first["opponent_type"]) == 2
    assert sorted(first["final_beliefs"]) == ["car_1", "car_2"]
    assert len(first["decision_times_ms"]) == first["steps"] or first["results"]["car_0"] != "objective"


@pytest.mark.parametrize("name", ["level1", "adaptive", "mixed", "random", "quantal", "noisy"])
def test_n_car_drivers_refuse_infos_of_another_number_of_cars(name):
    config = RoundaboutConfig(n_cars=3)
    env3 = roundabout_env.parallel_env(config=config)
    observations, infos = env3.reset(seed=0)
    policy = make_policy(name)
    policy.reset("car_0", RoundaboutConfig(), seed=0)  # told two cars, shown three
    with pytest.raises(ValueError, match=r"observation must have shape \(25,\) for n_cars = 2, got \(39,\)"):
        policy.act(observations["car_0"], infos["car_0"])
    with pytest.raises(ValueError, match=r"info\['state'\] must be finite \(2, 4\).*n_cars = 2"):
        policy.act(np.zeros(25), infos["car_0"])
    policy.reset("car_2", config, seed=0)
    short = dict(infos["car_2"], active=np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match=r"info\['active'\] must have shape \(3,\)"):
        policy.act(observations["car_2"], short)
    lacking = dict(infos["car_2"], exit_arm=infos["car_2"]["exit_arm"][:2])
    with pytest.raises(ValueError, match=r"info\['exit_arm'\] must have shape \(3,\).*got shape \(2,\)"):
        policy.act(observations["car_2"], lacking)
    without = {key: value for key, value in infos["car_2"].items() if key != "route_index"}
    with pytest.raises(ValueError, match=r"info lacks \['route_index'\]"):
        policy.act(observations["car_2"], without)
    if name != "random":  # the random driver reads no agent index
        with pytest.raises(
            ValueError, match=r"unknown agent 'car_3'; agents are \['car_0', 'car_1', 'car_2'\]"
        ):
            make_policy(name).reset("car_3", config)


@pytest.mark.parametrize("name, why", [("switching", "watches the one other car")])
def test_two_car_drivers_refuse_n_cars_at_reset(name, why):
    with pytest.raises(
        ValueError,
        match=rf"drives with n_cars in \{{2\}} only \(.*{why}.*\), but the env's config has n_cars = 4",
    ):
        make_policy(name).reset("car_0", RoundaboutConfig(n_cars=4))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["explicit", "ppo"])
def test_trained_policies_refuse_n_cars_at_reset(name):
    pytest.importorskip("torch")
    if name == "ppo":
        pytest.importorskip("stable_baselines3")
    with pytest.raises(
        ValueError,
        match=r"n_cars in \{2\} only \(.*trained on two-car.*\), but the env's config has n_cars = 3",
    ):
        make_policy(name).reset("car_0", RoundaboutConfig(n_cars=3))


@pytest.mark.slow
def test_reproduce_cars_plays_n_car_encounters_tied_to_their_config(tmp_path, capsys):
    import json

    from agents.cli import main

    args = ["reproduce", "--episodes", "2", "--ego", "level1", "--out", str(tmp_path)]
    assert main(args + ["--cars", "3"]) == 0
    printed = capsys.readouterr().out
    assert (
        "| cars | ego (car_0) |" in printed
        and "| 3 | level1 | 2 |" in printed
        and "ego at objective" in printed
    )
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["config"]["n_cars"] == 3
    records = [json.loads(line) for line in (tmp_path / "encounters_level1.jsonl").read_text().splitlines()]
    assert {r["settings"]["config_hash"] for r in records} == {RoundaboutConfig(n_cars=3).config_hash()}
    assert all(len(r["opponent_type"]) == 2 and len(r["results"]) == 3 for r in records)
    assert main(args + ["--skip-fig3", "--skip-fig6"]) == 2  # two cars refuse the three-car records
    assert "config_hash" in capsys.readouterr().err
    assert main(args + ["--cars", "3", "--config", '{"n_cars": 4}']) == 2
    assert "disagree" in capsys.readouterr().err


def test_recorded_frames_of_an_adaptive_car_among_three_show_a_belief_bar_per_other_car():
    from agents.media.frames import frame_annotations

    config = RoundaboutConfig(n_cars=3)
    env = roundabout_env.parallel_env(config=config)
    policies = {
        "car_0": make_policy("adaptive"),
        "car_1": make_policy("level1"),
        "car_2": make_policy("level2"),
    }
    result = run_episode(env, policies, seed=2)
    labels, beliefs = frame_annotations(result, {}, 5)
    assert sorted(labels) == ["car_0", "car_1", "car_2"]
    assert beliefs == {
        "car_0": {other: result.car_beliefs["car_0"][other][4] for other in ("car_1", "car_2")}
    }
