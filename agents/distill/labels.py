"""Traffic states and their labels from the exact solver.

A *record* is one traffic state seen by one car (the ego): both poses, both routes (entry and
exit arm), both route indices, which cars are on the road, and the ego's index. Its labels are
the level-k game of the state, for both cars and every level k = 0 .. 3 (:data:`LABEL_LEVELS`):

* ``level_q[car, k]``: the best cumulative reward below each first action of the car's level-k
  best response (level 0: the other car held still; level k ≥ 1: against the other car's
  level-(k−1) sequence), :func:`agents.drivers.game.level_values`, searched only where the
  explicit controller's training reads it (the ego's levels 2 and 3, the opponent's 1 and 2;
  zeros elsewhere, and everywhere in data sets labelled without values);
* ``level_action[car, k]``: that car's level-k first action, the first action of the best value
  (ties to the smallest action, as the solver's smallest sequence index); −1 for a car off the road.

Every label of the explicit controller is one of these (:func:`adaptive_labels`), exactly as
:class:`agents.drivers.adaptive.AdaptivePolicy` computes them (ego e, opponent o): the opponent's
type-1 and type-2 first actions ``opp_type1``, ``opp_type2`` are its level-1 and level-2 ones, and
ζ(X) = ``opp_type1 != opp_type2`` (a critical state, NN_B's label); γ_ego*(X, η), the ego's best
response to the opponent's type-η trajectory (NN_A's label), is the ego's level-(η + 1) action;
η(X, γ_opp) (NN_C's label) is :func:`agents.drivers.adaptive.nearest_type` of γ_opp against the
two opponent actions, on critical states only. The distilled level-k drivers
(:mod:`agents.explicit.level_k`) learn the ego's level-0, 1 and 2 actions. With the opponent off
the road every level of the ego is its best sequence alone (what the adaptive controller does then).

The labels are computed by :class:`Labeller`: the compiled game of :mod:`agents.drivers.game` on
many states at once (one copy per state, every (car, level) sequence of a state searched once,
the copies shared dynamically between threads), equal to the reference :class:`GameSnapshot`
(:func:`label_snapshot`; tests/test_distill_labels.py).

States come from two sources: random states over the roadway (:func:`random_records`) and the
states visited in closed-loop encounters (:func:`closed_loop_records`), the latter also with the
explicit controller driving (DAgger rounds).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from agents.drivers.game import check_threads, copy_level_labels, share_copies, slot_pools
from agents.drivers.level_k import GameSnapshot
from agents.drivers.tree_search import search_model
from agents.policy import empty_traffic
from roundabout_env import AGENTS, RoundaboutModel
from roundabout_env.features import Feature, car_features
from roundabout_env.routes import advance_route
from roundabout_env.seeds import encounter_seeds

#: Levels labelled for each car: 0 .. 3 (the level-k drivers read 0 .. 2, the adaptive
#: controller's best responses to type-1 and type-2 are levels 2 and 3).
LABEL_LEVELS = 4
#: The record arrays and their dtypes (first axis: records).
RECORD_FIELDS = {
    "poses": np.float64,  # (N, 2, 4) x [m], y [m], θ [rad], v [m/s] of car_0 and car_1
    "arms": np.int8,  # (N, 2, 2) entry arm, exit arm
    "route_index": np.int16,  # (N, 2)
    "active": np.bool_,  # (N, 2)
    "ego": np.int8,  # (N,)
    "level_action": np.int8,  # (N, 2, LABEL_LEVELS) each car's level-k first action, −1 off the road
    "level_q": np.float32,  # (N, 2, LABEL_LEVELS, 6) each car's level-k best value per first action
}
STATE_FIELDS = ("poses", "arms", "route_index", "active", "ego")
_FIELD_SHAPES = {
    "poses": (2, 4),
    "arms": (2, 2),
    "route_index": (2,),
    "active": (2,),
    "ego": (),
    "level_action": (2, LABEL_LEVELS),
    "level_q": (2, LABEL_LEVELS, 6),
}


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
    """(opp_type1, opp_type2, ego_best η=1, ego_best η=2) of one state for one ego, exact: the
    reference form of :func:`adaptive_labels`, on a :class:`GameSnapshot`."""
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


def label_info(model: RoundaboutModel, info: dict, ego: int) -> dict:
    """The labels of one state (an env info dict, or :func:`record_info`) for ego car ``ego``."""
    type1, type2, best1, best2 = label_snapshot(GameSnapshot(model, info), ego)
    return {
        "opp_type1": type1,
        "opp_type2": type2,
        "zeta": type1 >= 0 and type1 != type2,
        "ego_best": (best1, best2),
    }


def adaptive_labels(records: dict) -> dict[str, np.ndarray]:
    """The explicit controller's labels of every record, from its level labels (module docstring):
    ``opp_type1``, ``opp_type2`` int8 (N,) (−1 without an opponent), ``ego_best`` int8 (N, 2) for
    η = 1, 2, ``ego_q`` float32 (N, 2, 6) the ego's values behind them, ``opp_q`` float32 (N, 2, 6)
    the opponent's as type-1 and type-2 (zeros without an opponent)."""
    rows = np.arange(len(records["ego"]))
    ego = records["ego"].astype(np.int64)
    opponent = 1 - ego
    action, q = records["level_action"], records["level_q"]
    return {
        "opp_type1": action[rows, opponent, 1],
        "opp_type2": action[rows, opponent, 2],
        "ego_best": action[rows, ego, 2:4],
        "ego_q": q[rows, ego, 2:4],
        "opp_q": q[rows, opponent, 1:3],
    }


class Labeller:
    """The level labels of many two-car states in one call: one copy of the compiled game per
    state (:func:`agents.drivers.game.copy_level_labels`), the copies handed out one at a time to
    ``threads`` threads (:func:`agents.drivers.game.share_copies`). Labels do not depend on the
    thread count or on which states are labelled together (each copy starts a new memo).

    Every car's actions at every level are labelled (they cost little: each (car, level) sequence
    is one search); its values per first action (one search per first action's bound, several
    times the cost) only where the caller's mask asks for them.

    Args:
        model: the shared RoundaboutModel (two cars).
        threads: 1 .. NUMBA_NUM_THREADS.
        chunk: states per call of the compiled game (bounds the traffic arrays: about 20 kB a state).
    """

    def __init__(self, model: RoundaboutModel, threads: int = 1, chunk: int = 2048):
        if model.config.n_cars != 2:
            raise ValueError(
                f"the labels are of two-car states; the model has n_cars = {model.config.n_cars}"
            )
        self.model = model
        self.threads = check_threads(threads)
        self.chunk = int(chunk)
        self._search_model = search_model(model)
        self._pools = slot_pools(model.config, LABEL_LEVELS)
        self._traffic = empty_traffic(model.config, self.chunk)
        self._actions = np.full((self.chunk, 2, LABEL_LEVELS), -1, dtype=np.int64)
        self._values = np.zeros((self.chunk, 2, LABEL_LEVELS, model.config.n_actions))
        self._mask = np.zeros((self.chunk, 2, LABEL_LEVELS), dtype=bool)
        self._executor = (
            ThreadPoolExecutor(self.threads, thread_name_prefix="labeller") if self.threads > 1 else None
        )

    def label(self, poses, arms, route_index, active, value_mask=None) -> tuple[np.ndarray, np.ndarray]:
        """(level_action int8 (M, 2, LABEL_LEVELS), level_q float64 (M, 2, LABEL_LEVELS, A)) of M
        states: poses (M, 2, 4), arms (M, 2, 2) of (entry, exit), route_index (M, 2), active (M, 2);
        ``value_mask`` bool (M, 2, LABEL_LEVELS): the (state, car, level) values to search (None:
        none; the others are zeros)."""
        count = len(poses)
        if value_mask is None:
            value_mask = np.zeros((count, 2, LABEL_LEVELS), dtype=bool)
        value_mask = np.asarray(value_mask, dtype=bool)
        if value_mask.shape != (count, 2, LABEL_LEVELS):
            raise ValueError(f"value_mask must be bool ({count}, 2, {LABEL_LEVELS}), got {value_mask.shape}")
        actions = np.full((count, 2, LABEL_LEVELS), -1, dtype=np.int8)
        q = np.zeros((count, 2, LABEL_LEVELS, self.model.config.n_actions))
        for start in range(0, count, self.chunk):
            stop = min(count, start + self.chunk)
            self._load(poses[start:stop], arms[start:stop], route_index[start:stop], active[start:stop])
            self._mask[: stop - start] = value_mask[start:stop]
            self._run(stop - start)
            actions[start:stop] = self._actions[: stop - start]
            q[start:stop] = self._values[: stop - start]
        return actions, q

    def _load(self, poses, arms, route_index, active) -> None:
        t = self._traffic
        count = len(poses)
        t.poses[:count] = poses
        t.route_index[:count] = route_index
        t.active[:count] = active
        t.active[count:] = False
        for b in range(count):
            for car in range(2):
                entry, exit_arm = int(arms[b][car][0]), int(arms[b][car][1])
                if (entry, exit_arm) == (t.entry_arm[b, car], t.exit_arm[b, car]):
                    continue
                route = self.model.route(entry, exit_arm)
                t.routes[b, car] = 0.0
                t.routes[b, car, : len(route)] = route
                t.route_length[b, car] = len(route)
                t.entry_arm[b, car], t.exit_arm[b, car] = entry, exit_arm

    def _run(self, count: int) -> None:
        self._actions[:] = -1
        self._values[:] = 0.0
        args = (self._mask, self._search_model, self._traffic, self._pools)
        out = (self._actions, self._values)
        if self._executor is None:
            for b in range(count):
                copy_level_labels(b, 0, *args, *out)
            return
        share_copies(
            self._executor,
            self.threads,
            list(range(count)),
            lambda b, slot: copy_level_labels(b, slot, *args, *out),
        )


#: The values a record of the explicit controller's data needs (its auxiliary training targets,
#: :func:`adaptive_labels`): the ego's at levels 2 and 3, the opponent's at levels 1 and 2.
EGO_VALUE_LEVELS, OPPONENT_VALUE_LEVELS = (2, 3), (1, 2)


class RecordBuffer:
    """Accumulates traffic states and their records (one per ego); ``arrays()`` labels the states
    not labelled yet in one batch (:class:`Labeller`, each state once for all its egos) and gives
    the RECORD_FIELDS arrays. ``with_values``: also search the values the records' auxiliary
    targets need (:data:`EGO_VALUE_LEVELS`, :data:`OPPONENT_VALUE_LEVELS`; False: actions only)."""

    def __init__(self, model: RoundaboutModel, threads: int = 1, with_values: bool = True):
        self.model = model
        self.with_values = with_values
        self.labeller = Labeller(model, threads)
        self.states: list[tuple] = []  # (poses, arms, route_index, active) per state
        self.record_state: list[int] = []  # the state of each record
        self.record_ego: list[int] = []
        self.level_action = np.zeros((0, 2, LABEL_LEVELS), dtype=np.int8)
        self.level_q = np.zeros((0, 2, LABEL_LEVELS, model.config.n_actions))

    def __len__(self) -> int:
        return len(self.record_ego)

    def add_state(self, poses, arms, route_index, active, egos=(0, 1)) -> None:
        """One traffic state, a record for each listed ego on the road (labelled by ``arrays``)."""
        egos = [int(ego) for ego in egos if active[ego]]
        if not egos:
            return
        self.states.append((poses, arms, route_index, active))
        for ego in egos:
            self.record_state.append(len(self.states) - 1)
            self.record_ego.append(ego)

    def _value_mask(self, first: int) -> np.ndarray:
        """bool (S, 2, LABEL_LEVELS) for the states from ``first`` on: the values their records need
        (:data:`EGO_VALUE_LEVELS` of each ego, :data:`OPPONENT_VALUE_LEVELS` of its opponent on
        the road), or none without ``with_values``."""
        mask = np.zeros((len(self.states) - first, 2, LABEL_LEVELS), dtype=bool)
        if not self.with_values:
            return mask
        for state, ego in zip(self.record_state, self.record_ego):
            if state < first:
                continue
            row = mask[state - first]
            row[ego, list(EGO_VALUE_LEVELS)] = True
            if self.states[state][3][1 - ego]:
                row[1 - ego, list(OPPONENT_VALUE_LEVELS)] = True
        return mask

    def arrays(self, limit: int | None = None) -> dict[str, np.ndarray]:
        done = len(self.level_action)
        if done < len(self.states):
            poses, arms, route_index, active = (np.array(field) for field in zip(*self.states[done:]))
            actions, q = self.labeller.label(poses, arms, route_index, active, self._value_mask(done))
            self.level_action = np.concatenate([self.level_action, actions])
            self.level_q = np.concatenate([self.level_q, q])
        rows = np.array(self.record_state[:limit], dtype=np.int64)
        stored = (
            [np.array([self.states[i][field] for i in rows]) for field in range(4)] if len(rows) else None
        )
        out = {}
        for name, dtype in RECORD_FIELDS.items():
            if stored is None:
                out[name] = np.zeros((0, *_FIELD_SHAPES[name]), dtype=dtype)
            elif name in STATE_FIELDS[:4]:
                out[name] = stored[STATE_FIELDS.index(name)].astype(dtype)
            elif name == "ego":
                out[name] = np.array(self.record_ego[:limit], dtype=dtype)
            else:
                out[name] = getattr(self, name)[rows].astype(dtype)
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


def random_records(
    model: RoundaboutModel, count: int, seed, with_values: bool = True
) -> dict[str, np.ndarray]:
    """``count`` labelled random states (one ego each: the car on the road / a random car);
    ``with_values`` as for :class:`RecordBuffer`."""
    rng = np.random.default_rng(seed)
    buffer = RecordBuffer(model, with_values=with_values)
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
    model: RoundaboutModel,
    count: int,
    seed,
    pairings=CLOSED_LOOP_PAIRINGS,
    policy_kwargs: dict | None = None,
    with_values: bool = True,
) -> tuple[dict, list[int]]:
    """Labelled states visited in seeded encounters until ``count`` records are gathered
    (``with_values`` as for :class:`RecordBuffer`).

    Encounter seeds are drawn from ``seed`` in [10^6, 2^31) so that they never coincide with the
    evaluation encounters (seeds 0..N-1 of ``roundabout reproduce``). Returns the arrays and the
    encounter seeds used.
    """
    import roundabout_env
    from agents.registry import make_policy

    rng = np.random.default_rng(seed)
    env = roundabout_env.parallel_env(config=model.config)
    buffer = RecordBuffer(model, with_values=with_values)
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
