"""Traffic states and their labels from the exact solver.

A *record* is one traffic state seen by one car (the ego): both poses, both routes (entry and
exit arm), both route indices, which cars are on the road, and the ego's index. Its labels come
from :class:`agents.drivers.level_k.GameSnapshot` only, exactly as
:class:`agents.drivers.adaptive.AdaptivePolicy` computes them (ego e, opponent o):

* ``opp_type1``, ``opp_type2``: the opponent's first action as a type-1 (level-1) and as a type-2
  (level-2) driver; ζ(X) = ``opp_type1 != opp_type2`` (a critical state, NN_B's label);
* ``ego_best[η-1]``: γ_ego*(X, η), the ego's first action of its best response to the opponent's
  type-η trajectory (NN_A's label);
* ``ego_q``, ``opp_q``: the best cumulative reward of each first action (the maximum over the
  leaves below it) in the same searches; auxiliary training targets only (the labels are the
  solver's own argmax);
* η(X, γ_opp) (NN_C's label) is :func:`agents.drivers.adaptive.nearest_type` of γ_opp against the two
  opponent actions, on critical states only; it is derived from the two stored actions when the
  data set is loaded.

With the opponent off the road there is no opponent action (-1) and ``ego_best`` holds the ego's
best sequence alone (what the adaptive controller does then) for both η.

States come from two sources: random states over the roadway (:func:`random_records`) and the
states visited in closed-loop encounters (:func:`closed_loop_records`), the latter also with the
explicit controller driving (DAgger rounds).
"""

from __future__ import annotations

import math

import numpy as np

from agents.drivers.level_k import GameSnapshot
from roundabout_env import AGENTS, RoundaboutModel
from roundabout_env.features import Feature, car_features
from roundabout_env.routes import advance_route
from roundabout_env.seeds import encounter_seeds

#: The record arrays and their dtypes (first axis: records).
RECORD_FIELDS = {
    "poses": np.float64,  # (N, 2, 4) x, y, θ, v of car_0 and car_1
    "arms": np.int8,  # (N, 2, 2) entry arm, exit arm
    "route_index": np.int16,  # (N, 2)
    "active": np.bool_,  # (N, 2)
    "ego": np.int8,  # (N,)
    "opp_type1": np.int8,  # (N,) -1 without an opponent
    "opp_type2": np.int8,
    "ego_best": np.int8,  # (N, 2) for η = 1, 2
    "ego_q": np.float32,  # (N, 2, 6) the ego's best value per first action, for η = 1, 2
    "opp_q": np.float32,  # (N, 2, 6) the opponent's, as type-1 and type-2 (0 without an opponent)
}
STATE_FIELDS = ("poses", "arms", "route_index", "active", "ego")


def record_info(poses, arms, route_index, active) -> dict:
    """A minimal info dict (what GameSnapshot and the features read) for one state."""
    arms = np.asarray(arms, dtype=np.int64)
    return {
        "state": np.asarray(poses, dtype=np.float64),
        "active": np.asarray(active, dtype=bool),
        "entry_arm": arms[:, 0].copy(),
        "exit_arm": arms[:, 1].copy(),
        "route_index": np.asarray(route_index, dtype=np.int64),
    }


def info_state(info: dict) -> tuple:
    """(poses (2, 4), arms (2, 2), route_index (2,), active (2,)) copied out of an env info dict."""
    return (
        np.array(info["state"], dtype=np.float64),
        np.stack([info["entry_arm"], info["exit_arm"]], axis=1),
        np.array(info["route_index"]),
        np.array(info["active"], dtype=bool),
    )


def action_values(game: GameSnapshot, car: int, other_trajectory) -> np.ndarray:
    """Best value per first action of ``car`` against ``other_trajectory`` (None: alone)."""
    return game.first_action_values(car, other_trajectory)


def label_snapshot(game: GameSnapshot, ego: int) -> tuple[int, int, int, int]:
    """(opp_type1, opp_type2, ego_best η=1, ego_best η=2) of one state for one ego, exact."""
    opponent = 1 - ego
    if not game.other_present(ego):
        alone = game.first_action(game.level_leaf(ego, 0))
        return -1, -1, alone, alone
    type1 = game.level_leaf(opponent, 1)
    type2 = game.level_leaf(opponent, 2)
    best1, _ = game.best_response(ego, game.trajectory(opponent, type1))
    best2, _ = game.best_response(ego, game.trajectory(opponent, type2))
    return (
        game.first_action(type1),
        game.first_action(type2),
        game.first_action(best1),
        game.first_action(best2),
    )


def snapshot_values(game: GameSnapshot, ego: int) -> tuple[np.ndarray, np.ndarray]:
    """(ego_q (2, 6), opp_q (2, 6)): per-first-action values of the searches behind the labels."""
    opponent = 1 - ego
    n = game.n_actions
    if not game.other_present(ego):
        alone = action_values(game, ego, None)
        return np.stack([alone, alone]), np.zeros((2, n))
    ego_q = np.stack(
        [action_values(game, ego, game.trajectory(opponent, game.level_leaf(opponent, k))) for k in (1, 2)]
    )
    opp_q = np.stack(
        [action_values(game, opponent, game.trajectory(ego, game.level_leaf(ego, k))) for k in (0, 1)]
    )
    return ego_q, opp_q


def label_info(model: RoundaboutModel, info: dict, ego: int) -> dict:
    """The labels of one state (an env info dict, or :func:`record_info`) for ego car ``ego``."""
    type1, type2, best1, best2 = label_snapshot(GameSnapshot(model, info), ego)
    return {
        "opp_type1": type1,
        "opp_type2": type2,
        "zeta": type1 >= 0 and type1 != type2,
        "ego_best": (best1, best2),
    }


class RecordBuffer:
    """Accumulates labelled records; ``arrays()`` gives the RECORD_FIELDS arrays."""

    def __init__(self, model: RoundaboutModel):
        self.model = model
        self.rows: dict[str, list] = {name: [] for name in RECORD_FIELDS}

    def __len__(self) -> int:
        return len(self.rows["ego"])

    def add_state(self, poses, arms, route_index, active, egos=(0, 1)) -> None:
        """Label one traffic state for each listed ego on the road (one shared snapshot)."""
        info = record_info(poses, arms, route_index, active)
        game = GameSnapshot(self.model, info)
        for ego in egos:
            if not active[ego]:
                continue
            type1, type2, best1, best2 = label_snapshot(game, ego)
            ego_q, opp_q = snapshot_values(game, ego)
            for name, value in (
                ("poses", poses),
                ("arms", arms),
                ("route_index", route_index),
                ("active", active),
                ("ego", ego),
                ("opp_type1", type1),
                ("opp_type2", type2),
                ("ego_best", (best1, best2)),
                ("ego_q", ego_q),
                ("opp_q", opp_q),
            ):
                self.rows[name].append(value)

    def arrays(self, limit: int | None = None) -> dict[str, np.ndarray]:
        out = {}
        for name, dtype in RECORD_FIELDS.items():
            values = self.rows[name][:limit]
            shape = {
                "poses": (0, 2, 4),
                "arms": (0, 2, 2),
                "route_index": (0, 2),
                "active": (0, 2),
                "ego_best": (0, 2),
                "ego_q": (0, 2, 6),
                "opp_q": (0, 2, 6),
            }.get(name, (0,))
            out[name] = np.array(values, dtype=dtype) if values else np.zeros(shape, dtype=dtype)
        return out


# -- random states over the roadway ---------------------------------------------------------
def _sample_car(model: RoundaboutModel, rng: np.random.Generator, entry: int | None = None):
    """(pose (4,), (entry, exit), route_index) of one car somewhere along a random route, near its
    reference path, or None when the draw is not a decision state (off road, objective passed)."""
    cfg = model.config
    if entry is None:
        entry = int(rng.integers(4))
    exit_arm = (entry + int(rng.integers(1, 4))) % 4
    route = model.route(entry, exit_arm)
    points = route[:, :2]
    radius = np.hypot(points[:, 0], points[:, 1])
    segments = np.arange(1, len(route))
    if rng.random() < 0.6:  # most interaction happens on and near the ring
        near = segments[radius[segments] < cfg.outer_radius + 12.0]
        segments = near if len(near) else segments
    k = int(rng.choice(segments))
    u = rng.random()
    start, end = points[k - 1], points[k]
    direction = end - start
    length = float(np.hypot(*direction))
    direction = direction / length if length > 0 else route[k, 2:4]
    if rng.random() < 0.7:
        lateral, heading_noise = rng.normal(0.0, 0.5), rng.normal(0.0, 0.15)
    else:
        lateral, heading_noise = rng.uniform(-2.0, 2.0), rng.normal(0.0, 0.5)
    normal = np.array([-direction[1], direction[0]])
    x, y = start + u * (end - start) + lateral * normal
    heading = math.atan2(direction[1], direction[0]) + heading_noise
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    speed = float(rng.uniform(0.0, cfg.v_max)) if rng.random() < 0.85 else float(rng.choice([0.0, cfg.v_max]))
    index = int(advance_route(float(x), float(y), route, k - 1))
    if index >= len(route):
        return None
    pose = np.array([x, y, heading, speed])
    phi = car_features(pose, route, index, exit_arm, pose, False, model.table, model.zones)
    if phi[Feature.OFF_ROAD] < 0:  # off road: the env would have ended this car's episode
        return None
    return pose, (entry, exit_arm), index


def random_state(
    model: RoundaboutModel,
    rng: np.random.Generator,
    absent_probability: float = 0.1,
    near_probability: float = 0.5,
):
    """One random decision state over the roadway: (poses, arms, route_index, active).

    Each car lies on a random route at a random point (60 %: on or near the ring), within a
    few metres of the route's reference path and roughly along it, at a random speed; route
    indices follow the positions (``advance_route`` from the segment the car is on). Half the
    time the opponent is drawn within 20 m of the ego; 10 % of the states have the opponent
    off the road. Draws that the env could not produce (c-zones overlapping, a car off road or
    past its objective) are drawn again.
    """
    cfg = model.config
    while True:
        first = _sample_car(model, rng)
        if first is None:
            continue
        present = rng.random() >= absent_probability
        near = rng.random() < near_probability
        for _ in range(200):
            second = _sample_car(model, rng)
            if second is None or second[1][0] == first[1][0]:
                continue
            gap = float(np.hypot(*(first[0][:2] - second[0][:2])))
            if near and gap > 20.0:
                continue
            if present:
                phi = car_features(
                    first[0],
                    model.route(*first[1]),
                    first[2],
                    first[1][1],
                    second[0],
                    True,
                    model.table,
                    model.zones,
                )
                if phi[Feature.COLLISION] < 0:
                    continue
            break
        else:
            continue
        poses = np.array([first[0], second[0]])
        arms = np.array([first[1], second[1]])
        index = np.array([first[2], second[2]])
        active = np.array([True, present])
        if rng.random() < 0.5:  # either car may be the ego
            poses, arms, index, active = (
                poses[::-1].copy(),
                arms[::-1].copy(),
                index[::-1].copy(),
                active[::-1].copy(),
            )
        _ = cfg
        return poses, arms, index, active


def random_records(model: RoundaboutModel, count: int, seed) -> dict[str, np.ndarray]:
    """``count`` labelled random states (one ego each: the car on the road / a random car)."""
    rng = np.random.default_rng(seed)
    buffer = RecordBuffer(model)
    while len(buffer) < count:
        poses, arms, index, active = random_state(model, rng)
        egos = [int(np.flatnonzero(active)[0])] if not active.all() else [int(rng.integers(2))]
        buffer.add_state(poses, arms, index, active, egos=egos)
    return buffer.arrays(count)


# -- closed-loop encounters -------------------------------------------------------------------
#: Who drives in the closed-loop sources: (car_0, car_1) policy names and their weights.
CLOSED_LOOP_PAIRINGS = ((("adaptive", "mixed"), 0.7), (("mixed", "mixed"), 0.3))


def visit_states(env, policies: dict, seed: int):
    """Play one encounter; yield (poses, arms, route_index, active, egos) at every step, egos
    being the cars that decide there."""
    observations, infos = env.reset(seed=seed)
    for agent, policy_seed in zip(AGENTS, encounter_seeds(seed).policies):
        policies[agent].reset(agent, env.config, seed=policy_seed)
    while env.agents:
        deciding = [AGENTS.index(a) for a in env.agents]
        poses, arms, index, active = info_state(infos[env.agents[0]])
        yield poses, arms, index, active, deciding
        actions = {agent: policies[agent].act(observations[agent], infos[agent]) for agent in env.agents}
        observations, _, _, _, step_infos = env.step(actions)
        infos = {agent: step_infos[agent] for agent in env.agents}


def closed_loop_records(
    model: RoundaboutModel, count: int, seed, pairings=CLOSED_LOOP_PAIRINGS, policy_kwargs: dict | None = None
) -> tuple[dict, list[int]]:
    """Labelled states visited in seeded encounters until ``count`` records are gathered.

    Encounter seeds are drawn from ``seed`` in [10^6, 2^31) so that they never coincide with the
    evaluation encounters (seeds 0..N-1 of ``roundabout reproduce``). Returns the arrays and the
    encounter seeds used.
    """
    import roundabout_env
    from agents.registry import make_policy

    rng = np.random.default_rng(seed)
    env = roundabout_env.parallel_env(config=model.config)
    buffer = RecordBuffer(model)
    names = [p for p, _ in pairings]
    weights = np.array([w for _, w in pairings], dtype=float)
    seeds = []
    while len(buffer) < count:
        episode_seed = int(rng.integers(10**6, 2**31 - 1))
        pair = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        kwargs = policy_kwargs or {}
        policies = {agent: make_policy(name, **kwargs.get(name, {})) for agent, name in zip(AGENTS, pair)}
        seeds.append(episode_seed)
        for poses, arms, index, active, egos in visit_states(env, policies, episode_seed):
            buffer.add_state(poses, arms, index, active, egos=egos)
            if len(buffer) >= count:
                break
    return buffer.arrays(count), seeds
