"""The roundabout game of N cars (the paper's two by default) as a PettingZoo ParallelEnv, and its
AEC form."""

from __future__ import annotations

import numbers

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.wrappers import BaseWrapper

from . import core, pcg64
from .actions import Action
from .config import RoundaboutConfig, coerce_config
from .core import start_route_index  # noqa: F401  (re-exported: roundabout_env.env.start_route_index)
from .episode_rules import (
    CAR_RESULTS,
    NO_OUTCOME,
    OUTCOMES,
    RESULT_NAMES,
    RESULT_NONE,
    RESULT_OBJECTIVE,
    cut_short,
    episode_outcome,
)
from .features import FEATURE_NAMES, Feature
from .global_state import global_state, state_space
from .model import RoundaboutModel
from .names import AGENTS, agent_names, check_encounter_cars
from .observations import observation_space, observe
from .scenarios import scenario_from_options
from .seeds import scenario_seed
from .training_reward import RewardShaping

__all__ = [
    "AGENTS",
    "CAR_RESULTS",
    "NO_OUTCOME",
    "OUTCOMES",
    "RESULT_NAMES",
    "RoundaboutParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
]


class RoundaboutParallelEnv(ParallelEnv):
    """N cars at a single-lane four-arm roundabout (Tian et al., CDC 2018: N = 2, the default).

    ## Description
    Each car ``car_0`` .. ``car_{N-1}`` (N = ``config.n_cars``, 1 to 8; 2 by default, the
    paper's game) enters from an arm and must leave by its objective exit, driving
    counter-clockwise around the island, without colliding, leaving the road or crossing the
    markings between opposite directions. All cars act at once every Δt = 0.25 s. The traffic
    state and its transition are :mod:`roundabout_env.core` (docs/traffic_core.md).

    ## Action Space
    ``Discrete(6)``, the paper's action set (``roundabout_env.Action``):

    ===  ===========  ==============  ===============
    id   name         a [m/s²]        ω [rad/s]
    ===  ===========  ==============  ===============
    0    MAINTAIN     0               0
    1    ACCELERATE   2.5             0
    2    DECELERATE   −2.5            0
    3    HARD_BRAKE   −5              0
    4    TURN_LEFT    0               +π/4
    5    TURN_RIGHT   0               −π/4
    ===  ===========  ==============  ===============

    ## Observation Space
    A float32 Box per car, ego-centric: 25 values for N ≤ 2, and one slot of 14 more per further
    other car, nearest first, for N > 2 (25 + 14·(N − 2)); the tables are in
    :mod:`roundabout_env.observations`.

    ## Rewards
    The paper's stage reward R = wᵀΦ of the state the actions lead to, with the features φ1..φ6
    (collision, off_road, distance, safety, marking, speed) and w = [1000, 500, 5, 100, 50, 1];
    see :mod:`roundabout_env.features`. With N cars φ1 (φ4) is −1 when the car's c-zone (s-zone)
    overlaps that of any other car on the road. R is about −300 to −500 per step (the level of
    φ3), returns −10k to −70k. With ``reward="training"`` (or a
    :class:`roundabout_env.training_reward.RewardShaping`) each car gets the training reward of
    the single-agent RL section instead, about +0.1 per step of progress, +5 at the objective,
    −10 to −21 for any other end (:mod:`roundabout_env.training_reward`).

    ## Starting State
    ``reset(seed=..., options=...)``: a seeded random encounter (cars on entry lanes of
    different arms; with N > 4 two cars on some arms, queued at least 8 m apart), a named
    scenario ``options={"scenario": "fig3"}`` (two cars), or cars placed by hand
    ``options={"initial_state": [[x, y, θ, v], ...], "routes": [(entry, exit), ...]}``, one row
    per car. Hand-placed cars must start on the road, on their routes and apart (a ValueError
    names the car and why; :func:`roundabout_env.scenarios.start_problems`) unless
    ``options["allow_invalid_start"] = True``.
    What a seed fixes (here the scenario, in ``agents.run_episode`` also the policies' seeds) is
    :func:`roundabout_env.seeds.encounter_seeds`; ``reset()`` without a seed continues the
    generator of the last seeded reset.

    ## Episode End
    A car terminates when its c-zone overlaps another car's (every car in the overlap,
    "collision"), when its c-zone leaves the road ("off_road"), or when it passes its objective
    reference point ("objective"); it then leaves the road. All remaining cars are truncated at
    ``max_steps`` ("timeout") or when no car has moved for ``deadlock_steps`` ("deadlock"). When
    the last car is done, ``env.outcome`` (a name) and ``infos[agent]["outcome"]`` (its code)
    give the episode's outcome: success (every car reached its objective cleanly), else the
    first of collision, off_road, marking (a marking was crossed at some step), deadlock,
    timeout that happened. ``env.results`` names each car's result (None while it drives).

    ## Global state
    ``state()`` is a flat float32 vector of 13 values per car (pose, speed, route progress,
    current reference point, objective exit arm, presence) in ``state_space``, for centralised
    critics; the table is in :mod:`roundabout_env.global_state`. The raw float64 (N, 4) poses are
    ``state_array``.

    ## Info
    ``infos[agent]`` has the same keys at reset and every step, every value a Python int or a
    fixed-shape numpy array (no None, no nested dict), so that MARL libraries can batch them
    (N = ``config.n_cars``; the arrays of N rows are the same for every agent of a step):

    =================  ==============  ============================================================
    key                dtype, shape    meaning
    =================  ==============  ============================================================
    features           float64 (6,)    φ1..φ6 of this car (zeros at reset; index with
                                       :class:`roundabout_env.features.Feature`)
    state              float64 (N, 4)  (x, y, θ, v) of car_0 .. car_{N-1} [m, m, rad, m/s]
    active             bool (N,)       which cars are on the road
    entry_arm          int64 (N,)      each car's entry arm 0..3
    exit_arm           int64 (N,)      each car's objective exit arm 0..3
    route_index        int64 (N,)      each car's current route reference point index (= its
                                       route's length once it passed its objective)
    reference_point    float64 (N, 2)  each car's objective reference point (x, y) [m]
    current_reference  float64 (N, 2)  each car's current route reference point (x, y) [m]
    last_action        int64 (N,)      the action each car applied in this step; -1
                                       (``roundabout_env.core.NO_ACTION``) at reset and for cars
                                       that did not act
    step               int             steps so far
    result             int             this car's result code
                                       (``roundabout_env.episode_rules.RESULT_*``; 0 while it
                                       drives); its name is ``roundabout_env.RESULT_NAMES[code]``
    outcome            int             the encounter's outcome code, -1
                                       (``roundabout_env.NO_OUTCOME``) until the last car is done;
                                       its name is ``roundabout_env.OUTCOMES[code]``
    =================  ==============  ============================================================

    A car's routes are ``roundabout_env.model.shared_model(config).route(entry_arm[k],
    exit_arm[k])``.

    ## Stepping, as PettingZoo's own envs do
    ``step(actions)`` needs an action for every agent in ``env.agents``. Actions for agents that
    have finished (``possible_agents`` not in ``agents``) are ignored, as PettingZoo's
    ``aec_to_parallel`` envs ignore them (torchrl's masked wrappers send them); an agent name
    that was never in ``possible_agents`` is a ValueError. After the last car finished,
    ``step(...)`` returns five empty dicts (RLlib steps once more when the last step ends one car
    by termination and another by truncation); ``reset()`` starts the next episode.

    ## Arguments
    ``render_mode``: None, "rgb_array" or "human". ``config``: a RoundaboutConfig, a dict of
    overrides (``{"n_cars": 4}``), or None for the defaults. ``max_cycles``: the step limit
    (PettingZoo's name for ``config.max_steps``, which it sets; an int 1..100000). ``reward``:
    "paper" (R = wᵀΦ, the default), "training" (the training reward with its defaults) or a
    :class:`~roundabout_env.training_reward.RewardShaping`. For libraries that want every agent
    at every step, :func:`roundabout_env.parallel_env` with ``absorbing=True``
    (:class:`roundabout_env.absorbing.AbsorbingParallelEnv`).

    ## Examples
    >>> import roundabout_env
    >>> env = roundabout_env.parallel_env()
    >>> observations, infos = env.reset(seed=0)
    >>> observations["car_0"].shape
    (25,)
    >>> env = roundabout_env.parallel_env(config={"n_cars": 4})
    >>> observations, infos = env.reset(seed=0)
    >>> env.agents, observations["car_0"].shape
    (['car_0', 'car_1', 'car_2', 'car_3'], (53,))
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "name": "roundabout_v0",
        "is_parallelizable": True,
    }

    def __init__(
        self,
        render_mode: str | None = None,
        config: RoundaboutConfig | dict | None = None,
        max_cycles: int | None = None,
        reward: str | RewardShaping = "paper",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.model = RoundaboutModel(_with_max_cycles(coerce_config(config), max_cycles))
        self.config: RoundaboutConfig = self.model.config
        self.possible_agents = list(agent_names(check_encounter_cars(self.config.n_cars)))
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._observation_space = observation_space(self.config)
        self._action_space = spaces.Discrete(self.config.n_actions)
        self.state_space = state_space(self.config)
        #: The training reward's parameters, or None for the paper's reward.
        self.reward_shaping = _reward_shaping(reward)
        self._np_random, self._np_random_seed = seeding.np_random(None)
        #: The Generator a seeded reset sets to its seed's state (pcg64.seeded_state: that of
        #: seeding.np_random(seed), without building one, ~30 µs) and swaps in once its scenario
        #: is drawn, so that a reset that raises leaves the env's generator as it was.
        self._spare_random = np.random.Generator(np.random.PCG64(0))
        self._renderer = None
        self._has_reset = False

    # -- spaces ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        self._check_agent_name(agent)
        return self._action_space

    def _check_reset(self, what: str) -> None:
        """Raise a RuntimeError for ``what`` (a method or attribute) used before the first reset."""
        if not self._has_reset:
            raise RuntimeError(f"{what} used before reset(); call env.reset() first")

    def _check_agent_name(self, agent) -> int:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._index[agent]

    # -- reset ----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:  # the generator of seeding.np_random(seed), on the spare Generator
            rng, rng_seed = self._spare_random, scenario_seed(seed)
            pcg64.store(rng, pcg64.seeded_state(rng_seed))
        elif not self._has_reset:
            rng, rng_seed = seeding.np_random(None)
        else:
            rng, rng_seed = self._np_random, self._np_random_seed
        scenario = scenario_from_options(self.config, options, rng)  # raises before any change
        if rng is self._spare_random:
            self._spare_random = self._np_random
        self._np_random, self._np_random_seed = rng, rng_seed
        self._traffic = core.start_traffic(self.model, scenario.poses, scenario.routes)
        traffic = self._traffic
        self._cars = np.arange(self.config.n_cars)
        self._reference_points = traffic.routes[self._cars, traffic.route_length - 1, :2].copy()
        self._reference_index: list[int] = []  # the route indices of _current_reference
        self._current_reference = np.zeros((self.config.n_cars, 2))
        self._results = np.full(self.config.n_cars, RESULT_NONE, dtype=np.int64)
        self._outcome = NO_OUTCOME
        self._marking_crossed = False
        self._last_action = np.full(self.config.n_cars, core.NO_ACTION, dtype=np.int64)
        self._features = np.zeros((self.config.n_cars, len(FEATURE_NAMES)))
        self._previous_distance = np.full(self.config.n_cars, np.nan)  # φ3 of the last step
        self._stopped_steps = 0
        self._step = 0
        self._has_reset = True
        self.agents = list(self.possible_agents)
        if self._renderer is not None:
            self._renderer.reset()
        observations = self._observe(self.possible_agents)
        infos = self._info(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    # -- step: _simulate, _rewards, _is_terminated, _is_truncated, _info ------------------------
    def _validate_actions(self, actions) -> list[int]:
        """The actions of ``env.agents`` as ints (those of finished agents are ignored), or a
        TypeError/ValueError saying what is wrong."""
        self._check_reset("step()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict mapping each agent in env.agents {self.agents} to an action, "
                f"got {type(actions).__name__}"
            )
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r} in actions; agents are {self.possible_agents}")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(
                f"missing action for agent(s) {missing}; give one for each of env.agents = {self.agents}"
            )
        return [validate_action(actions[agent], agent, self.config.n_actions) for agent in self.agents]

    def step(self, actions):
        chosen = self._validate_actions(actions)  # raises before any change
        if not self.agents:  # the episode is over: nothing acts (PettingZoo's converted envs)
            return {}, {}, {}, {}, {}
        acting = list(self.agents)
        phi, events = self._simulate(acting, chosen)
        terminations = self._is_terminated(acting, phi, events)
        truncations = self._is_truncated(acting, terminations)
        rewards = self._rewards(acting, phi)
        ended = [agent for agent in acting if terminations[agent] or truncations[agent]]
        if ended:
            active = self._traffic.active.copy()
            active[[self._index[agent] for agent in ended]] = False
            self._traffic = self._traffic._replace(active=active)
            self.agents = [agent for agent in acting if agent not in ended]
        if not self.agents:
            self._outcome = int(episode_outcome(self._results, self._marking_crossed))
        observations = self._observe(acting)
        infos = self._info(acting)
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _simulate(self, acting: list[str], chosen: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Apply the actions through the traffic core: (Φ (N, 6), end events (N,)); Φ of cars that
        are not acting is 0."""
        action_ids = np.full(self.config.n_cars, core.NO_ACTION, dtype=np.int64)
        for agent, action in zip(acting, chosen):
            action_ids[self._index[agent]] = action
        self._last_action = action_ids
        self._traffic, phi, events = core.step(self._traffic, action_ids, self.model)
        self._features = phi
        self._step += 1
        return phi, events

    def _rewards(self, acting: list[str], phi: np.ndarray) -> dict[str, float]:
        """R = wᵀΦ of each acting car, or its training reward (after the end rules: it reads
        the cars' results)."""
        rewards = core.stage_rewards(phi, self.model.weights)
        if self.reward_shaping is not None:
            distance = phi[:, Feature.DISTANCE]
            objective = self._results == RESULT_OBJECTIVE
            ended = np.zeros(self.config.n_cars, dtype=bool)
            ended[[self._index[agent] for agent in acting]] = True
            ended &= self._results != RESULT_NONE
            rewards = self.reward_shaping.shape(
                rewards,
                distance,
                self._previous_distance,
                ended & objective,
                ended & ~objective,
                self.model.weights,
            )
            self._previous_distance = distance.copy()
        return {agent: float(rewards[self._index[agent]]) for agent in acting}

    def _is_terminated(self, acting: list[str], phi: np.ndarray, events: np.ndarray) -> dict[str, bool]:
        """Which acting cars end here (collision, off road, objective: their ``result``), and
        whether a marking was crossed."""
        terminations = {}
        for agent in acting:
            i = self._index[agent]
            if phi[i, Feature.MARKING] < 0:
                self._marking_crossed = True
            if events[i] != core.EVENT_NONE:
                self._results[i] = events[i]  # an end event's code is its result code
            terminations[agent] = bool(self._results[i] != RESULT_NONE)
        return terminations

    def _is_truncated(self, acting: list[str], terminations: dict[str, bool]) -> dict[str, bool]:
        """Truncate every car still on the road on a deadlock (no such car has moved faster than
        ``stop_speed`` for ``deadlock_steps`` steps) or at ``max_steps``."""
        cfg = self.config
        poses = self._traffic.poses
        still_on_road = [agent for agent in acting if not terminations[agent]]
        moving = any(poses[self._index[agent], 3] > cfg.stop_speed for agent in still_on_road)
        self._stopped_steps = 0 if moving else self._stopped_steps + 1
        truncation = cut_short(
            bool(still_on_road), self._stopped_steps, self._step, cfg.deadlock_steps, cfg.max_steps
        )
        truncations = {}
        for agent in acting:
            truncations[agent] = truncation != RESULT_NONE and not terminations[agent]
            if truncations[agent]:
                self._results[self._index[agent]] = truncation
        return truncations

    # -- observations and infos -----------------------------------------------------------
    def _observe(self, agents) -> dict[str, np.ndarray]:
        rows = observe(self._traffic)
        return {agent: rows[self._index[agent]] for agent in agents}

    def _info(self, agents) -> dict:
        """The infos of ``agents`` (the table of the class docstring); the (N, ...) arrays are
        built once and shared by every agent of the step."""
        traffic = self._traffic
        shared = {
            "state": traffic.poses.copy(),
            "active": traffic.active.copy(),
            "entry_arm": traffic.entry_arm.copy(),
            "exit_arm": traffic.exit_arm.copy(),
            "route_index": traffic.route_index.copy(),
            "reference_point": self._reference_points.copy(),
            "current_reference": self._current_references(),
            "last_action": self._last_action.copy(),
            "step": self._step,
            "outcome": self._outcome,
        }
        features = self._features.copy()
        results = self._results.tolist()
        infos = {}
        for agent in agents:
            i = self._index[agent]
            infos[agent] = {"features": features[i], **shared, "result": results[i]}
        return infos

    def _current_references(self) -> np.ndarray:
        """A copy of each car's current route reference point, float64 (N, 2) [m]; looked up
        again only when a route index changed (a gate passed: every few steps), since the fancy
        index costs about as much as the rest of the info."""
        traffic = self._traffic
        route_index = traffic.route_index.tolist()
        if route_index != self._reference_index:
            index = np.minimum(traffic.route_index, traffic.route_length - 1)
            self._current_reference = traffic.routes[self._cars, index, :2]
            self._reference_index = route_index
        return self._current_reference.copy()

    # -- read-only views for runners and renderers (each a RuntimeError before the first reset) --
    @property
    def traffic(self) -> core.Traffic:
        """The traffic state (:class:`roundabout_env.core.Traffic`; its arrays are not to be
        written to)."""
        self._check_reset("traffic")
        return self._traffic

    @property
    def state_array(self) -> np.ndarray:
        """A copy of the traffic state: float64 (N, 4) of (x, y, θ, v) per car."""
        self._check_reset("state_array")
        return self._traffic.poses.copy()

    def state(self) -> np.ndarray:
        """PettingZoo's global state: float32 (13·N,) in ``state_space``, the layout of
        :mod:`roundabout_env.global_state`."""
        self._check_reset("state()")
        return global_state(self._traffic)

    @property
    def active(self) -> np.ndarray:
        self._check_reset("active")
        return self._traffic.active.copy()

    @property
    def step_count(self) -> int:
        self._check_reset("step_count")
        return self._step

    @property
    def car_routes(self) -> list[np.ndarray]:
        self._check_reset("car_routes")
        return [self._traffic.route(k) for k in range(self.config.n_cars)]

    @property
    def results(self) -> dict[str, str | None]:
        """Each car's result by name (``RESULT_NAMES``; None while it drives)."""
        self._check_reset("results")
        return {
            agent: RESULT_NAMES[code] for agent, code in zip(self.possible_agents, self._results.tolist())
        }

    @property
    def outcome(self) -> str | None:
        """The encounter's outcome by name (one of ``OUTCOMES``), None until the last car is done;
        None before the first reset."""
        if not self._has_reset or self._outcome == NO_OUTCOME:
            return None
        return OUTCOMES[self._outcome]

    # -- rendering ------------------------------------------------------------------------
    def render(self, labels: dict | None = None):
        """An H×W×3 uint8 frame ("rgb_array") or a window update ("human"); None without a mode."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        self._check_reset("render()")
        if self._renderer is None:
            from .rendering import RoundaboutRenderer

            self._renderer = RoundaboutRenderer(
                self.model, mode=self.render_mode, fps=self.metadata["render_fps"]
            )
        traffic = self._traffic
        return self._renderer.draw(traffic.poses, traffic.active, self._step * self.config.dt, labels=labels)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def validate_action(action, agent: str, n_actions: int) -> int:
    """The action as an int, or a TypeError/ValueError naming the agent, the value and what is allowed."""
    if type(action) is int and 0 <= action < n_actions:
        return action  # the common case, checked first: this runs every step for every car
    allowed = f"an integer action 0..{n_actions - 1} ({', '.join(a.name for a in Action)})"
    if isinstance(action, np.ndarray) and action.size == 1 and action.ndim <= 1:
        action = action.reshape(()).item() if np.issubdtype(action.dtype, np.integer) else action
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, numbers.Integral):
        raise TypeError(
            f"action for {agent} must be {allowed}, got {action!r} of type {type(action).__name__}"
        )
    if not 0 <= action < n_actions:
        raise ValueError(f"action for {agent} is {action!r}, out of range; allowed {allowed}")
    return int(action)


def _with_max_cycles(config: RoundaboutConfig, max_cycles) -> RoundaboutConfig:
    """``config`` with ``max_steps = max_cycles`` (None: as it is), or a ValueError for a bad
    value or one that disagrees with a step limit the config already sets."""
    if max_cycles is None:
        return config
    if (
        isinstance(max_cycles, bool)
        or not isinstance(max_cycles, numbers.Integral)
        or not 1 <= max_cycles <= 100_000
    ):
        raise ValueError(
            f"max_cycles (the step limit, config max_steps) must be an int in [1, 100000], got {max_cycles!r}"
        )
    if config.max_steps not in (RoundaboutConfig().max_steps, max_cycles):
        raise ValueError(
            f"max_cycles={max_cycles} and config max_steps={config.max_steps} are two step limits; give one"
        )
    return config.replace(max_steps=int(max_cycles))


def _reward_shaping(reward) -> RewardShaping | None:
    """None for the paper's reward, else the training reward's parameters; a ValueError for
    anything else."""
    if isinstance(reward, RewardShaping):
        return reward
    if reward == "paper":
        return None
    if reward == "training":
        return RewardShaping()
    raise ValueError(
        "reward must be 'paper', 'training' or a roundabout_env.training_reward.RewardShaping, "
        f"got {reward!r}"
    )


def parallel_env(
    render_mode: str | None = None,
    config: RoundaboutConfig | dict | None = None,
    max_cycles: int | None = None,
    reward: str | RewardShaping = "paper",
    absorbing: bool | str = False,
):
    """The PettingZoo ParallelEnv of the roundabout game (arguments: :class:`RoundaboutParallelEnv`);
    with ``absorbing=True`` (or "own") inside :class:`roundabout_env.absorbing.AbsorbingParallelEnv`,
    finished cars repeating their own done flags; ``absorbing="end"``: their flags False until
    the last car finishes."""
    env = RoundaboutParallelEnv(render_mode=render_mode, config=config, max_cycles=max_cycles, reward=reward)
    if absorbing is False:
        return env
    if absorbing not in (True, "own", "end"):
        raise ValueError(f"absorbing must be False, True, 'own' or 'end', got {absorbing!r}")
    from .absorbing import AbsorbingParallelEnv

    return AbsorbingParallelEnv(env, done="own" if absorbing is True else absorbing)


class ActionCheckedAEC(BaseWrapper):
    """An AEC env that checks each action in the ``step`` it is given (:func:`validate_action`).
    PettingZoo's converter only stores an action until every car has given one and then steps
    the parallel env, so without this a bad action of car_0 would be raised at car_1's step."""

    def step(self, action) -> None:
        agent = self.agent_selection
        if action is not None and not (self.terminations[agent] or self.truncations[agent]):
            validate_action(action, agent, self.action_space(agent).n)
        super().step(action)


def raw_env(
    render_mode: str | None = None,
    config: RoundaboutConfig | dict | None = None,
    max_cycles: int | None = None,
    reward: str | RewardShaping = "paper",
    absorbing: bool | str = False,
):
    """The AEC form of :func:`parallel_env` (same arguments), made with PettingZoo's own converter
    (each action checked in its own step: :class:`ActionCheckedAEC`)."""
    return ActionCheckedAEC(
        parallel_to_aec(
            parallel_env(
                render_mode=render_mode,
                config=config,
                max_cycles=max_cycles,
                reward=reward,
                absorbing=absorbing,
            )
        )
    )


env = raw_env
