"""The batched labeller (agents.distill.labels.Labeller) against the reference GameSnapshot: the
same level-k actions and values of every car at every level, on random and closed-loop states, on
any thread count and batch composition."""

from __future__ import annotations

import numpy as np
import pytest

import roundabout_env
from agents import make_policy
from agents.distill.labels import (
    LABEL_LEVELS,
    Labeller,
    RecordBuffer,
    adaptive_labels,
    info_state,
    label_snapshot,
    random_state,
    record_info,
    visit_states,
)
from agents.drivers.level_k import GameSnapshot
from roundabout_env import RoundaboutConfig
from roundabout_env.model import shared_model


def _states(count: int, seed: int):
    """``count`` random states and the states of two mixed-vs-adaptive encounters (every 3rd step)."""
    model = shared_model(RoundaboutConfig())
    rng = np.random.default_rng(seed)
    states = [random_state(model, rng) for _ in range(count)]
    env = roundabout_env.parallel_env()
    for episode in range(2):
        policies = {"car_0": make_policy("adaptive"), "car_1": make_policy("mixed")}
        visited = list(visit_states(env, policies, 1000 + seed + episode))
        states += [state[:4] for state in visited[::3]]
    return model, [np.array(field) for field in zip(*states)]


def _reference(game: GameSnapshot, car: int, k: int):
    """(first action, values per first action) of car's level-k best response on the snapshot."""
    return game.first_action(game.level_leaf(car, k)), game.first_action_values(car, game.predictions(car, k))


@pytest.mark.slow
def test_batched_labels_equal_the_game_snapshot():
    model, (poses, arms, index, active) = _states(40, seed=5)
    every = np.ones((len(poses), 2, LABEL_LEVELS), dtype=bool)
    actions, q = Labeller(model).label(poses, arms, index, active, every)
    assert actions.shape == (len(poses), 2, LABEL_LEVELS) and q.shape == (len(poses), 2, LABEL_LEVELS, 6)
    checked = 0
    for i in range(len(poses)):
        game = GameSnapshot(model, record_info(poses[i], arms[i], index[i], active[i]))
        for car in range(2):
            if not active[i, car]:
                assert (actions[i, car] == -1).all() and (q[i, car] == 0).all()
                continue
            for k in range(LABEL_LEVELS):
                action, values = _reference(game, car, k)
                assert actions[i, car, k] == action
                np.testing.assert_array_equal(q[i, car, k], values)  # bit-identical
                checked += 1
    assert checked > 200


@pytest.mark.slow
def test_labels_do_not_depend_on_threads_or_batches():
    model, (poses, arms, index, active) = _states(30, seed=8)
    mask = np.random.default_rng(0).random((len(poses), 2, LABEL_LEVELS)) < 0.5
    one = Labeller(model).label(poses, arms, index, active, mask)
    for labeller in (Labeller(model, threads=2), Labeller(model, chunk=7)):
        other = labeller.label(poses, arms, index, active, mask)
        np.testing.assert_array_equal(one[0], other[0])
        np.testing.assert_array_equal(one[1], other[1])
    reversed_ = Labeller(model).label(poses[::-1], arms[::-1], index[::-1], active[::-1], mask[::-1])
    np.testing.assert_array_equal(one[0], reversed_[0][::-1])
    np.testing.assert_array_equal(one[1], reversed_[1][::-1])
    actions_only, zeros = Labeller(model).label(poses, arms, index, active)
    np.testing.assert_array_equal(one[0], actions_only)
    assert not zeros.any()
    searched = mask & active[:, :, None]  # where a value was asked for, only there, and it is a real one
    assert np.isfinite(one[1][searched]).all() and (one[1][searched] != 0).any(axis=-1).all()
    assert not one[1][~mask].any()


@pytest.mark.slow
def test_records_carry_the_adaptive_controllers_labels():
    """adaptive_labels of the stored records are label_snapshot's (the explicit controller's
    labels), for both egos of closed-loop states and the lone ego of a state with one car."""
    model = shared_model(RoundaboutConfig())
    env = roundabout_env.parallel_env()
    buffer = RecordBuffer(model)
    policies = {"car_0": make_policy("adaptive"), "car_1": make_policy("mixed")}
    for poses, arms, index, active, egos in list(visit_states(env, policies, 77))[::4]:
        buffer.add_state(poses, arms, index, active, egos=egos)
    observations, infos = env.reset(seed=3)
    alone = info_state(infos["car_0"])
    alone[3][1] = False
    buffer.add_state(*alone, egos=(0, 1))
    records = buffer.arrays()
    assert len(records["ego"]) == len(buffer) and records["active"][-1].tolist() == [True, False]
    labels = adaptive_labels(records)
    for i in range(len(records["ego"])):
        ego = int(records["ego"][i])
        info = record_info(*(records[name][i] for name in ("poses", "arms", "route_index", "active")))
        game = GameSnapshot(model, info)
        for eta in (1, 2):  # the auxiliary targets: the ego's values against type-η, searched
            _, values = _reference(game, ego, eta + 1)
            np.testing.assert_array_equal(labels["ego_q"][i, eta - 1], values.astype(np.float32))
        info = record_info(
            records["poses"][i], records["arms"][i], records["route_index"][i], records["active"][i]
        )
        expected = label_snapshot(GameSnapshot(model, info), int(records["ego"][i]))
        got = (labels["opp_type1"][i], labels["opp_type2"][i], *labels["ego_best"][i])
        assert tuple(int(v) for v in got) == expected
    assert set(records["ego"].tolist()) == {0, 1}
