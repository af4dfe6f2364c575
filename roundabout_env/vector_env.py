"""B encounters of car_0's Gymnasium view stepped together: :class:`RoundaboutVectorEnv`.

``gymnasium.make_vec("roundabout_env/Roundabout-v0", num_envs=B, opponent=...)`` (the default
vectorization mode of the id) makes one. Copy i reset with seed s plays exactly the episode of
:class:`roundabout_env.gym_env.RoundaboutGymEnv` reset with seed s (the same trajectory, rewards,
terminations, ``result`` and ``outcome``; tests/test_vector_env.py), and its unseeded autoresets
draw the next encounter seeds from the copy's own generator as the single env's resets do.

One step of all copies is:

1. the opponents' actions of every copy in one call of a *batched opponent*
   (:class:`BatchedOpponent`: the driver of a registered policy, ``make_policy(name).driver``,
   e.g. the level-k, mixed and adaptive planners' compiled parallel loop over the copies);
2. one compiled call, :func:`step_copies`: for every copy the traffic core's transition
   (:func:`roundabout_env.core.transition`), R = wᵀΦ per car, the end rules of the parallel env
   (collision, off road, objective; deadlock and the step limit; which cars leave; the outcome)
   and car_0's observation (:func:`roundabout_env.observations.build_observations`);
3. the copies whose car_0 just finished while the others can still change the outcome (the
   single env's "the others drive on alone" rule): steps 1 and 2 again for those copies only,
   until none is left; then their ``info["outcome"]``.

The traffic of all copies lives in the arrays of :class:`VectorTraffic` (B = num_envs, N =
n_cars, K = the longest route of the road). A reset is one copy at a time, in Python around
the compiled scenario sampler (:func:`roundabout_env.scenarios.random_scenario`): it happens
once per episode.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import NamedTuple, Protocol

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from . import core
from .config import RoundaboutConfig
from .episode_rules import (
    NO_OUTCOME,
    OUTCOMES,
    RESULT_NAMES,
    RESULT_NONE,
    cut_short,
    episode_outcome,
    outcome_may_change,
    outcome_once_car_0_left,
)
from .features import N_FEATURES, Feature, stage_reward
from .gym_env import POLICY_PROVIDERS, is_entry_point, load_entry_point
from .model import RoundaboutModel
from .names import agent_names, check_encounter_cars
from .observations import build_observations, observation_size
from .observations import observation_space as car_observation_space
from .scenarios import scenario_from_options
from .seeds import encounter_seeds


class VectorTraffic(NamedTuple):
    """The traffic of B copies, each :class:`roundabout_env.core.Traffic` of N cars, plus the
    episode state of the parallel env. Arrays are the env's own, updated in place every step;
    read them, do not write them.

    poses float64 (B, N, 4) of (x [m], y [m], θ [rad], v [m/s]); route_index, entry_arm,
    exit_arm, route_length int64 (B, N); active bool (B, N) (the car is on the road); routes
    float64 (B, N, K, 6) (rows past route_length are zeros); last_action int64 (B, N) (the action
    each car applied in the last step, −1 at reset and for cars not acting); results int8 (B, N)
    (RESULT_* codes); steps int64 (B,) (steps of the encounter so far, the drive-on included).
    """

    poses: np.ndarray
    route_index: np.ndarray
    active: np.ndarray
    entry_arm: np.ndarray
    exit_arm: np.ndarray
    routes: np.ndarray
    route_length: np.ndarray
    last_action: np.ndarray
    results: np.ndarray
    steps: np.ndarray


class BatchedOpponent(Protocol):
    """The policies of cars 1 .. N − 1 of all B copies, deciding in one call (any
    :class:`agents.policy.Driver`: a driver decides for any car it is asked to).

    ``bind(num_envs, config)`` once; ``reset(copy, seeds)`` when copy ``copy`` starts an
    encounter, with ``seeds`` the N policy seeds of :func:`roundabout_env.seeds.encounter_seeds`
    (seeds[k] is car_k's, as the single env resets car_k's policy); ``act(traffic, mask, out)``
    writes into ``out`` int64 (B, N) the action of every car k ≥ 1 with ``mask[b, k]`` (bool (B, N))
    from :class:`VectorTraffic` ``traffic``: exactly the action the single policy, reset with the
    same seed and shown the same state, would take.
    """

    name: str

    def bind(self, num_envs: int, config: RoundaboutConfig) -> None: ...

    def reset(self, copy: int, seeds: tuple[int, ...]) -> None: ...

    def act(self, traffic: VectorTraffic, mask: np.ndarray, out: np.ndarray) -> None: ...


def resolve_batched_opponent(opponent) -> BatchedOpponent:
    """A batched opponent object as given; a ``"module:attr"`` entry point (called with no
    arguments); or a policy name: the ``driver`` of the scalar policy the installed policy
    provider makes of it (entry-point group ``roundabout_env.policy_makers``; the package's own,
    ``agents.registry.make_policy``, makes views of drivers, :class:`agents.policy.DriverPolicy`),
    so that this module imports no driver code (docs/design.md section 3)."""
    if isinstance(opponent, str):
        if is_entry_point(opponent):
            return _check_batched(load_entry_point(opponent)(), opponent)
        providers = sorted(entry_points(group=POLICY_PROVIDERS), key=lambda provider: provider.name)
        if not providers:
            raise ValueError(
                f"opponent={opponent!r} is a policy name, but no policy provider is installed (entry-point "
                f"group {POLICY_PROVIDERS!r}); install roundabout-env with its drivers, or pass a batched "
                "opponent object or a 'module:attr' entry point"
            )
        driver = getattr(providers[0].load()(opponent), "driver", None)
        if driver is None:
            raise ValueError(
                f"no batched form of policy {opponent!r}: its policy is not a view of a driver (has no "
                "'driver'); pass a batched opponent object or a 'module:attr' entry point"
            )
        return _check_batched(driver, opponent)
    return _check_batched(opponent, opponent)


def _check_batched(opponent, given):
    if not all(callable(getattr(opponent, method, None)) for method in ("bind", "reset", "act")):
        raise TypeError(
            "the vector env's opponent must be a policy name, a 'module:attr' entry point or a batched "
            "opponent with bind(num_envs, config), reset(copy, seeds) and act(traffic, mask, out) "
            f"(roundabout_env.vector_env.BatchedOpponent), got {given!r}"
        )
    return opponent


@njit(cache=True)
def step_copies(
    mask,
    actions,
    poses,
    route_index,
    active,
    routes,
    route_length,
    exit_arm,
    last_action,
    results,
    steps,
    stopped,
    marking,
    outcome,
    controls,
    dt,
    v_max,
    table,
    zones,
    weights,
    stop_speed,
    deadlock_steps,
    max_steps,
    observe,
    rewards,
    terminated,
    truncated,
    phi,
    observations,
):
    """One step of the parallel env for every copy b with ``mask[b]``, in place.

    In: mask bool (B,); actions int64 (B, N) (ignored for cars not on the road); the traffic
    arrays of :class:`VectorTraffic` (read and written); stopped int64 (B,) (steps without a car
    moving faster than ``stop_speed`` [m/s]), marking bool (B,) (a marking was crossed), outcome
    int64 (B,) (NO_OUTCOME or an OUTCOMES code, set when the last car is done); the model's
    controls, dt [s], v_max [m/s], road table, zones and weights; the config's
    ``deadlock_steps`` and ``max_steps``; ``observe``: write car_0's observation.
    Out, for the masked copies: rewards float64 (B, N) (R = wᵀΦ, 0 for cars not acting),
    terminated and truncated bool (B, N), phi float64 (B, N, 6), and with ``observe``
    observations float32 (B, obs_size) (car_0's). The rule is
    :meth:`roundabout_env.env.RoundaboutParallelEnv.step`'s, step for step."""
    n_copies, n = poses.shape[0], poses.shape[1]
    new_poses = np.empty((n, 4))
    new_index = np.empty(n, dtype=np.int64)
    events = np.empty(n, dtype=np.int64)
    rows = np.empty((n, observations.shape[1]), dtype=np.float32)
    for b in range(n_copies):
        if not mask[b]:
            continue
        core.transition(
            poses[b],
            route_index[b],
            active[b],
            actions[b],
            routes[b],
            route_length[b],
            exit_arm[b],
            controls,
            dt,
            v_max,
            table,
            zones,
            new_poses,
            new_index,
            phi[b],
            events,
        )
        poses[b] = new_poses
        route_index[b] = new_index
        steps[b] += 1
        moving = False
        still_on_road = False
        for k in range(n):
            terminated[b, k] = False
            truncated[b, k] = False
            rewards[b, k] = 0.0
            if not active[b, k]:
                last_action[b, k] = -1
                continue
            last_action[b, k] = actions[b, k]
            rewards[b, k] = stage_reward(phi[b, k], weights)
            if phi[b, k, Feature.MARKING] < 0.0:
                marking[b] = True
            if events[k] != core.EVENT_NONE:
                results[b, k] = events[k]
            terminated[b, k] = results[b, k] != RESULT_NONE
            if not terminated[b, k]:
                still_on_road = True
                if new_poses[k, 3] > stop_speed:
                    moving = True
        stopped[b] = 0 if moving else stopped[b] + 1
        truncation = cut_short(still_on_road, stopped[b], steps[b], deadlock_steps, max_steps)
        any_left = False
        for k in range(n):
            if not active[b, k]:
                continue
            if truncation != RESULT_NONE and not terminated[b, k]:
                truncated[b, k] = True
                results[b, k] = truncation
            if terminated[b, k] or truncated[b, k]:
                active[b, k] = False
            else:
                any_left = True
        if not any_left:
            outcome[b] = episode_outcome(results[b], marking[b])
        if observe:
            build_observations(
                poses[b], active[b], routes[b], route_index[b], route_length[b], exit_arm[b], rows
            )
            observations[b] = rows[0]


@njit(cache=True)
def drive_on_pending(mask, active, results, out):
    """out bool (B,): copies of ``mask`` whose car_0 is done and whose other cars still on the
    road could change the outcome (:func:`roundabout_env.episode_rules.outcome_may_change`, the
    single view's rule). ``out`` may be ``mask`` itself."""
    for b in range(mask.shape[0]):
        out[b] = mask[b] and outcome_may_change(results[b], active[b])


@njit(cache=True)
def observe_copy(b, poses, active, routes, route_index, route_length, exit_arm, observations):
    """Write car_0's observation of copy b into ``observations[b]`` (after a reset)."""
    rows = np.empty((poses.shape[1], observations.shape[1]), dtype=np.float32)
    build_observations(poses[b], active[b], routes[b], route_index[b], route_length[b], exit_arm[b], rows)
    observations[b] = rows[0]


class RoundaboutVectorEnv(VectorEnv):
    """B copies of ``roundabout_env/Roundabout-v0`` (car_0's view) stepped in one call.

    ``gymnasium.make_vec("roundabout_env/Roundabout-v0", num_envs=B, opponent="level1")``, or
    ``RoundaboutVectorEnv(num_envs=B, opponent=..., config=..., render_mode=..., autoreset_mode=...)``.

    Args:
        num_envs: B ≥ 1, the number of copies.
        opponent: the policy of the other cars: a name ("mixed", "level0", "level1", "level2",
            "adaptive", "random"), a ``"module:attr"`` entry point, or a :class:`BatchedOpponent`.
            Each copy's opponent is reset with its encounter's policy seeds, as in the single env.
        render_mode: None or "rgb_array" (``render()`` gives a tuple of B frames, H×W×3 uint8).
        config: a RoundaboutConfig, a dict of overrides or None (default), for every copy.
        autoreset_mode: Gymnasium's ``AutoresetMode``: NEXT_STEP (default: the step after a copy's
            episode ended resets it, ignores its action and returns its first observation with
            reward 0) or SAME_STEP (the copy is reset in the step that ended its episode; the last
            observation is in ``infos["final_obs"]``, that step's infos in ``infos["final_info"]``).
        max_episode_steps: accepted for ``make_vec``'s sake; must be None (the step limit is
            ``config.max_steps``).

    Spaces: ``single_action_space`` Discrete(6), ``action_space`` MultiDiscrete([6] * B); the
    observation is car_0's float32 (B, 25) for N = 2. ``step(actions)`` takes int actions of
    shape (B,) and returns observations (B, obs_size) float32, rewards (B,) float64 (R = wᵀΦ of
    car_0), terminated and truncated bool (B,) and infos, a dict of arrays over the copies (with
    Gymnasium's ``"_key"`` masks for the keys only some copies have): ``features`` float64 (B, 6)
    (car_0's Φ), ``step`` int64 (B,), ``result`` (car_0's result, where its episode ended),
    ``outcome`` (the encounter's, same copies) and ``encounter_seed`` (where a copy was reset).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        opponent="mixed",
        render_mode: str | None = None,
        config: RoundaboutConfig | dict | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        if max_episode_steps is not None:
            raise ValueError(
                f"max_episode_steps={max_episode_steps!r}: the step limit is config['max_steps'] "
                "(pass config={'max_steps': ...})"
            )
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        if autoreset_mode not in modes and autoreset_mode not in [mode.value for mode in modes]:
            raise ValueError(
                f"autoreset_mode must be AutoresetMode.NEXT_STEP or SAME_STEP (DISABLED is not supported), "
                f"got {autoreset_mode!r}"
            )
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.model = RoundaboutModel(config)
        self.config: RoundaboutConfig = self.model.config
        self.n_cars = check_encounter_cars(self.config.n_cars)
        self.agents = agent_names(self.n_cars)
        self.opponent = resolve_batched_opponent(opponent) if self.n_cars > 1 else None
        if self.opponent is not None:
            self.opponent.bind(self.num_envs, self.config)
        self.single_action_space = spaces.Discrete(self.config.n_actions)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = car_observation_space(self.config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._allocate()
        self._generators: list[np.random.Generator | None] = [None] * self.num_envs
        self._renderer = None
        self._has_reset = False

    def _allocate(self) -> None:
        b, n = self.num_envs, self.n_cars
        longest = max(
            len(self.model.route(entry, exit_arm))
            for entry in range(4)
            for exit_arm in range(4)
            if entry != exit_arm
        )
        self.traffic = VectorTraffic(
            poses=np.zeros((b, n, 4)),
            route_index=np.zeros((b, n), dtype=np.int64),
            active=np.zeros((b, n), dtype=bool),
            entry_arm=np.zeros((b, n), dtype=np.int64),
            exit_arm=np.zeros((b, n), dtype=np.int64),
            routes=np.zeros((b, n, longest, 6)),
            route_length=np.ones((b, n), dtype=np.int64),
            last_action=np.full((b, n), -1, dtype=np.int64),
            results=np.zeros((b, n), dtype=np.int8),
            steps=np.zeros(b, dtype=np.int64),
        )
        self._stopped = np.zeros(b, dtype=np.int64)
        self._marking = np.zeros(b, dtype=bool)
        self._outcome = np.full(b, NO_OUTCOME, dtype=np.int64)
        self._observations = np.zeros((b, observation_size(n)), dtype=np.float32)
        self._rewards = np.zeros((b, n))
        self._terminated = np.zeros((b, n), dtype=bool)
        self._truncated = np.zeros((b, n), dtype=bool)
        self._phi = np.zeros((b, n, N_FEATURES))
        self._actions = np.full((b, n), core.NO_ACTION, dtype=np.int64)
        self._opponent_mask = np.zeros((b, n), dtype=bool)
        self._pending = np.zeros(b, dtype=bool)
        self._ended = np.zeros(b, dtype=bool)  # NEXT_STEP: copies to reset at the next step
        self._encounter = np.zeros(b, dtype=np.int64)

    # -- reset ------------------------------------------------------------------------------------
    def _seeds(self, seed) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(
                    f"seed must be a non-negative int, a list of {self.num_envs} or None, got {seed}"
                )
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not hasattr(seed, "__len__"):
            raise TypeError(
                f"seed must be a non-negative int, a sequence of {self.num_envs} seeds (ints or None) or "
                f"None, got {seed!r} of type {type(seed).__name__}"
            )
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed is a sequence of {len(seeds)} seeds, but num_envs = {self.num_envs}")
        for value in seeds:
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0
            ):
                raise ValueError(f"every seed must be a non-negative int or None, got {value!r}")
        return [None if value is None else int(value) for value in seeds]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every copy: ``seed`` an int s (copy i gets s + i, as Gymnasium's vector envs),
        a sequence of B seeds (ints or None), or None (each copy draws its encounter seed from
        its own generator). ``options`` (a dict) are the single env's reset options, for every
        copy. Returns (observations (B, obs_size), infos) with ``infos["encounter_seed"]``."""
        seeds = self._seeds(seed)
        for copy, copy_seed in enumerate(seeds):
            self._reset_copy(copy, copy_seed, options)
        self._ended[:] = False
        self._has_reset = True
        infos = self._step_infos()
        self._add_reset_infos(infos, np.ones(self.num_envs, dtype=bool))
        return self._observations.copy(), infos

    def _reset_copy(self, copy: int, seed: int | None, options: dict | None = None) -> None:
        """Copy ``copy`` starts encounter ``seed`` (the single env's ``reset(seed=seed)``)."""
        if seed is not None or self._generators[copy] is None:
            self._generators[copy], _ = seeding.np_random(seed)
        encounter = seed if seed is not None else int(self._generators[copy].integers(2**31))
        seeds = encounter_seeds(encounter, self.n_cars)
        rng, _ = seeding.np_random(seeds.scenario)
        scenario = scenario_from_options(self.config, options, rng)
        start = core.start_traffic(self.model, scenario.poses, scenario.routes)
        t = self.traffic
        t.poses[copy] = start.poses
        t.route_index[copy] = start.route_index
        t.active[copy] = True
        t.entry_arm[copy] = start.entry_arm
        t.exit_arm[copy] = start.exit_arm
        t.routes[copy] = 0.0
        t.routes[copy, :, : start.routes.shape[1]] = start.routes
        t.route_length[copy] = start.route_length
        t.last_action[copy] = -1
        t.results[copy] = RESULT_NONE
        t.steps[copy] = 0
        self._stopped[copy] = 0
        self._marking[copy] = False
        self._outcome[copy] = NO_OUTCOME
        self._phi[copy] = 0.0
        self._encounter[copy] = encounter
        if self.opponent is not None:
            self.opponent.reset(copy, seeds.policies)
        observe_copy(
            copy, t.poses, t.active, t.routes, t.route_index, t.route_length, t.exit_arm, self._observations
        )

    # -- step -------------------------------------------------------------------------------------
    def _check_actions(self, actions) -> np.ndarray:
        array = np.asarray(actions)
        if array.shape != (self.num_envs,):
            raise ValueError(
                f"actions must have shape ({self.num_envs},), one action per copy, got shape {array.shape}"
            )
        if not (np.issubdtype(array.dtype, np.integer) or array.dtype == object):
            raise TypeError(
                f"actions must be integers 0..{self.config.n_actions - 1}, got dtype {array.dtype}"
            )
        if array.dtype == object:
            if not all(isinstance(a, (int, np.integer)) and not isinstance(a, bool) for a in array):
                raise TypeError(f"actions must be integers 0..{self.config.n_actions - 1}, got {actions!r}")
            array = array.astype(np.int64)
        bad = (array < 0) | (array >= self.config.n_actions)
        if bad.any():
            copy = int(np.argmax(bad))
            raise ValueError(
                f"action {array[copy]!r} of copy {copy} is out of range; "
                f"allowed 0..{self.config.n_actions - 1}"
            )
        return array.astype(np.int64, copy=False)

    def _decide(self, mask: np.ndarray) -> None:
        """The opponents' actions of the copies in ``mask`` into ``self._actions[:, 1:]``."""
        if self.opponent is None:
            return
        np.logical_and(self.traffic.active, mask[:, None], out=self._opponent_mask)
        self._opponent_mask[:, 0] = False
        if self._opponent_mask.any():
            self.opponent.act(self.traffic, self._opponent_mask, self._actions)

    def _simulate(self, mask: np.ndarray, observe: bool) -> None:
        t, model, cfg = self.traffic, self.model, self.config
        step_copies(
            mask,
            self._actions,
            t.poses,
            t.route_index,
            t.active,
            t.routes,
            t.route_length,
            t.exit_arm,
            t.last_action,
            t.results,
            t.steps,
            self._stopped,
            self._marking,
            self._outcome,
            model.controls,
            cfg.dt,
            cfg.v_max,
            model.table,
            model.zones,
            model.weights,
            cfg.stop_speed,
            cfg.deadlock_steps,
            cfg.max_steps,
            observe,
            self._rewards,
            self._terminated,
            self._truncated,
            self._phi,
            self._observations,
        )

    def step(self, actions):
        """Step every copy with its car_0 action (int, shape (B,)); see the class docstring."""
        if not self._has_reset:
            raise RuntimeError("step() called before reset(); call env.reset() first")
        actions = self._check_actions(actions)
        resetting = self._ended.copy()
        live = ~resetting
        self._actions[:] = core.NO_ACTION
        self._actions[:, 0] = actions
        self._decide(live)
        self._simulate(live, observe=True)
        rewards = np.where(live, self._rewards[:, 0], 0.0)
        terminated = live & self._terminated[:, 0]
        truncated = live & self._truncated[:, 0]
        done = terminated | truncated
        infos = self._step_infos()  # car_0's, before the others drive on
        drive_on_pending(done, self.traffic.active, self.traffic.results, self._pending)
        while self._pending.any():
            self._actions[:] = core.NO_ACTION
            self._decide(self._pending)
            self._simulate(self._pending, observe=False)
            drive_on_pending(self._pending, self.traffic.active, self.traffic.results, self._pending)
        self._add_end_infos(infos, done)
        observations = self._observations.copy()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if done.any():
                infos["final_obs"] = np.where(done[:, None], observations, 0.0).astype(np.float32)
                infos["_final_obs"] = done.copy()
                infos["final_info"] = infos.copy()
                for copy in np.flatnonzero(done):
                    self._reset_copy(int(copy), None)
                observations = self._observations.copy()
                infos["features"] = np.where(done[:, None], 0.0, infos["features"])
                infos["step"] = np.where(done, 0, infos["step"])
                for key in ("result", "outcome", "_result", "_outcome"):
                    infos.pop(key, None)
                self._add_reset_infos(infos, done)
        else:
            for copy in np.flatnonzero(resetting):
                self._reset_copy(int(copy), None)
            if resetting.any():
                observations = self._observations.copy()
                infos["features"][resetting] = 0.0
                infos["step"][resetting] = 0
                self._add_reset_infos(infos, resetting)
            self._ended = done
        return observations, rewards, terminated, truncated, infos

    # -- infos ------------------------------------------------------------------------------------
    def _step_infos(self) -> dict:
        """car_0's ``features`` (B, 6) and ``step`` (B,) of every copy."""
        return {"features": self._phi[:, 0].copy(), "step": self.traffic.steps.copy()}

    def _add_end_infos(self, infos: dict, done: np.ndarray) -> None:
        """``result`` (car_0's) and ``outcome`` (the encounter's) of the copies whose episode ended
        (``done``): object arrays with ``_result``/``_outcome`` masks."""
        if not done.any():
            return
        result = np.full(self.num_envs, None, dtype=object)
        outcome = np.full(self.num_envs, None, dtype=object)
        for copy in np.flatnonzero(done):
            results = self.traffic.results[copy]
            result[copy] = RESULT_NAMES[results[0]]
            if self._outcome[copy] != NO_OUTCOME:
                outcome[copy] = OUTCOMES[self._outcome[copy]]
            else:  # car_0 left the road; nothing the others do can change the outcome
                outcome[copy] = OUTCOMES[outcome_once_car_0_left(results)]
        infos.update(result=result, _result=done.copy(), outcome=outcome, _outcome=done.copy())

    def _add_reset_infos(self, infos: dict, reset: np.ndarray) -> None:
        infos["encounter_seed"] = np.where(reset, self._encounter, 0)
        infos["_encounter_seed"] = reset.copy()

    # -- rendering --------------------------------------------------------------------------------
    def render(self):
        """A tuple of B frames (H×W×3 uint8), one per copy, with render_mode "rgb_array"; None
        (and a warning) without a render mode."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if not self._has_reset:
            raise RuntimeError("render() used before reset(); call env.reset() first")
        if self._renderer is None:
            from .rendering import RoundaboutRenderer

            self._renderer = RoundaboutRenderer(self.model, mode="rgb_array", fps=self.metadata["render_fps"])
        t, dt = self.traffic, self.config.dt
        labels = {self.agents[0]: "agent"}
        name = getattr(self.opponent, "name", type(self.opponent).__name__)
        labels.update({agent: name for agent in self.agents[1:]})
        return tuple(
            self._renderer.draw(t.poses[b], t.active[b], t.steps[b] * dt, labels=labels).copy()
            for b in range(self.num_envs)
        )

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


__all__ = [
    "BatchedOpponent",
    "RESULT_NAMES",
    "RoundaboutVectorEnv",
    "VectorTraffic",
    "resolve_batched_opponent",
]
