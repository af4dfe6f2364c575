"""The two-car roundabout game as a PettingZoo ParallelEnv (and its AEC form)."""

from __future__ import annotations

import numbers

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .actions import Action
from .config import RoundaboutConfig
from .dynamics import step_pose
from .features import FEATURE_NAMES, car_features, stage_reward
from .model import RoundaboutModel
from .observations import build_observation, observation_space
from .routes import advance_route
from .scenarios import scenario_from_options
from .seeds import encounter_seeds

AGENTS = ("car_0", "car_1")
OUTCOMES = ("success", "collision", "off_road", "marking", "deadlock", "timeout")
CAR_RESULTS = ("objective", "collision", "off_road", "deadlock", "timeout")


class RoundaboutParallelEnv(ParallelEnv):
    """Two cars at a single-lane four-arm roundabout (Tian et al., CDC 2018).

    ## Description
    Each car ``car_0``, ``car_1`` enters from its own arm and must leave by its objective exit,
    driving counter-clockwise around the island, without colliding, leaving the road or crossing
    the markings between opposite directions. Both cars act at once every Δt = 0.25 s.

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
    A float32 Box of 25 values per car, ego-centric; the table is in
    :mod:`roundabout_env.observations`.

    ## Rewards
    The paper's stage reward R = wᵀΦ of the state the actions lead to, with the features φ1..φ6
    (collision, off_road, distance, safety, marking, speed) and w = [1000, 500, 5, 100, 50, 1];
    see :mod:`roundabout_env.features`.

    ## Starting State
    ``reset(seed=..., options=...)``: a seeded random encounter (both cars on entry lanes of
    different arms), a named scenario ``options={"scenario": "fig3"}``, or cars placed by hand
    ``options={"initial_state": [[x, y, θ, v], [x, y, θ, v]], "routes": [(entry, exit), ...]}``.
    Hand-placed cars must start on the road, on their routes and apart (a ValueError names the
    car and why; :func:`roundabout_env.scenarios.start_problems`) unless
    ``options["allow_invalid_start"] = True``.
    What a seed fixes (here the scenario, in ``agents.run_episode`` also the policies' seeds) is
    :func:`roundabout_env.seeds.encounter_seeds`; ``reset()`` without a seed continues the
    generator of the last seeded reset.

    ## Episode End
    A car terminates when its c-zone overlaps the other's (both cars, "collision"), when its
    c-zone leaves the road ("off_road"), or when it passes its objective reference point
    ("objective"); it then leaves the road. All remaining cars are truncated at ``max_steps``
    ("timeout") or when no car has moved for ``deadlock_steps`` ("deadlock"). When the last car
    is done, ``infos[agent]["outcome"]`` and ``env.outcome`` give the episode's outcome: success
    (both reached their objectives cleanly), else the first of collision, off_road, marking (a
    marking was crossed at some step), deadlock, timeout that happened.

    ## Info
    Every step and at reset, ``infos[agent]`` holds ``features`` (φ1..φ6, float64 (6,), zeros at
    reset), ``state`` (float64 (2, 4): (x, y, θ, v) of car_0 and car_1), ``active`` (bool (2,),
    which cars are on the road), ``objective`` (per agent: entry_arm, exit_arm, reference_point,
    current_reference, route_index), ``last_action`` (per agent: the action applied in this step,
    None at reset and for a car that has left), ``step``; when its episode ends, ``result`` (one of CAR_RESULTS), and
    when the last car is done, ``outcome``.

    ## Arguments
    ``render_mode``: None, "rgb_array" or "human". ``config``: a RoundaboutConfig, a dict of
    overrides, or None for the defaults.

    ## Examples
    >>> import roundabout_env
    >>> env = roundabout_env.parallel_env()
    >>> observations, infos = env.reset(seed=0)
    >>> observations["car_0"].shape
    (25,)
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "name": "roundabout_v0",
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, config: RoundaboutConfig | dict | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.model = RoundaboutModel(config)
        self.config: RoundaboutConfig = self.model.config
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._observation_space = observation_space(self.config)
        self._action_space = spaces.Discrete(self.config.n_actions)
        self._np_random, self._np_random_seed = seeding.np_random(None)
        self._renderer = None
        self._has_reset = False
        self.outcome: str | None = None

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
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; agents are {list(AGENTS)}")
        return AGENTS.index(agent)

    # -- reset ----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or not self._has_reset:
            rng, rng_seed = seeding.np_random(encounter_seeds(seed).scenario)
        else:
            rng, rng_seed = self._np_random, self._np_random_seed
        scenario = scenario_from_options(self.config, options, rng)  # raises before any change
        self._np_random, self._np_random_seed = rng, rng_seed
        self._poses = scenario.poses.astype(np.float64).copy()
        self._arms = scenario.routes
        self._routes = [self.model.route(entry, exit_) for entry, exit_ in scenario.routes]
        self._objective_points = [(float(route[-1, 0]), float(route[-1, 1])) for route in self._routes]
        self._route_index = [start_route_index(p, r) for p, r in zip(self._poses, self._routes)]
        self._active = np.ones(len(AGENTS), dtype=bool)
        self._results: list[str | None] = [None] * len(AGENTS)
        self._marking_crossed = False
        self._last_action: dict[str, int | None] = {agent: None for agent in AGENTS}
        self._features = np.zeros((len(AGENTS), len(FEATURE_NAMES)))
        self._stopped_steps = 0
        self._step = 0
        self.outcome = None
        self._has_reset = True
        self.agents = list(AGENTS)
        if self._renderer is not None:
            self._renderer.reset()
        observations = {agent: self._observe(i) for i, agent in enumerate(AGENTS)}
        infos = self._infos(AGENTS)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    # -- step -----------------------------------------------------------------------------
    def _validate_actions(self, actions) -> list[int]:
        self._check_reset("step()")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call env.reset() to start a new one")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict mapping each agent in env.agents {self.agents} to an action, got {type(actions).__name__}"
            )
        for agent in actions:
            if agent not in AGENTS:
                raise ValueError(f"unknown agent {agent!r} in actions; agents are {list(AGENTS)}")
            if agent not in self.agents:
                raise ValueError(
                    f"agent {agent!r} has finished its episode; give actions only for env.agents = {self.agents}"
                )
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(
                f"missing action for agent(s) {missing}; give one for each of env.agents = {self.agents}"
            )
        return [validate_action(actions[agent], agent, self.config.n_actions) for agent in self.agents]

    def step(self, actions):
        chosen = self._validate_actions(actions)  # raises before any change
        acting = list(self.agents)
        cfg = self.config
        self._last_action = {agent: None for agent in AGENTS}
        for agent, action in zip(acting, chosen):
            i = AGENTS.index(agent)
            accel, yaw_rate = self.model.controls[action]
            self._poses[i] = step_pose(*self._poses[i], accel, yaw_rate, cfg.dt, cfg.v_max)
            self._route_index[i] = advance_route(
                self._poses[i, 0], self._poses[i, 1], self._routes[i], self._route_index[i]
            )
            self._last_action[agent] = action
        self._step += 1
        features = {}
        for agent in acting:
            i = AGENTS.index(agent)
            j = 1 - i
            features[agent] = car_features(
                self._poses[i],
                self._routes[i],
                self._route_index[i],
                self._arms[i][1],
                self._poses[j],
                bool(self._active[j]),
                self.model.table,
                self.model.zones,
            )
        self._features[:] = 0.0
        rewards, terminations, truncations = {}, {}, {}
        for agent in acting:
            i = AGENTS.index(agent)
            phi = features[agent]
            self._features[i] = phi
            rewards[agent] = float(stage_reward(phi, self.model.weights))
            if phi[4] < 0:
                self._marking_crossed = True
            if phi[0] < 0:
                self._results[i] = "collision"
            elif phi[1] < 0:
                self._results[i] = "off_road"
            elif self._route_index[i] >= len(self._routes[i]):
                self._results[i] = "objective"
            terminations[agent] = self._results[i] is not None
        still_on_road = [agent for agent in acting if not terminations[agent]]
        moving = any(self._poses[AGENTS.index(agent), 3] > cfg.stop_speed for agent in still_on_road)
        self._stopped_steps = 0 if moving else self._stopped_steps + 1
        cut_short = None
        if still_on_road and self._stopped_steps >= cfg.deadlock_steps:
            cut_short = "deadlock"
        elif still_on_road and self._step >= cfg.max_steps:
            cut_short = "timeout"
        for agent in acting:
            truncations[agent] = cut_short is not None and not terminations[agent]
            if truncations[agent]:
                self._results[AGENTS.index(agent)] = cut_short
        for agent in acting:
            if terminations[agent] or truncations[agent]:
                self._active[AGENTS.index(agent)] = False
        self.agents = [agent for agent in acting if not (terminations[agent] or truncations[agent])]
        if not self.agents:
            self.outcome = self._episode_outcome()
        observations = {agent: self._observe(AGENTS.index(agent)) for agent in acting}
        infos = self._infos(acting, ended=[a for a in acting if terminations[a] or truncations[a]])
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _episode_outcome(self) -> str:
        results = self._results
        if "collision" in results:
            return "collision"
        if "off_road" in results:
            return "off_road"
        if self._marking_crossed:
            return "marking"
        if "deadlock" in results:
            return "deadlock"
        if "timeout" in results:
            return "timeout"
        return "success"

    # -- observations and infos -----------------------------------------------------------
    def _current_reference(self, i: int) -> np.ndarray:
        route = self._routes[i]
        return route[min(self._route_index[i], len(route) - 1), :2]

    def _observe(self, i: int) -> np.ndarray:
        j = 1 - i
        return build_observation(
            self._poses[i],
            self._current_reference(i),
            self._arms[i][1],
            self._poses[j],
            self._current_reference(j),
            self._arms[j][1],
            bool(self._active[j]),
        )

    def _infos(self, agents, ended=()) -> dict:
        state = self._poses.copy()
        active = self._active.copy()
        objective = {}
        for i, agent in enumerate(AGENTS):
            reference = self._current_reference(i)
            objective[agent] = {
                "entry_arm": self._arms[i][0],
                "exit_arm": self._arms[i][1],
                "reference_point": self._objective_points[i],
                "current_reference": (float(reference[0]), float(reference[1])),
                "route_index": int(self._route_index[i]),
            }
        last_action = dict(self._last_action)
        infos = {}
        for agent in agents:
            i = AGENTS.index(agent)
            info = {
                "features": self._features[i].copy(),
                "state": state,
                "active": active,
                "objective": objective,
                "last_action": last_action,
                "step": self._step,
            }
            if agent in ended:
                info["result"] = self._results[i]
            if self.outcome is not None:
                info["outcome"] = self.outcome
            infos[agent] = info
        return infos

    # -- read-only views for runners and renderers (each a RuntimeError before the first reset) --
    @property
    def state_array(self) -> np.ndarray:
        """A copy of the traffic state: float64 (2, 4) of (x, y, θ, v) per car."""
        self._check_reset("state_array")
        return self._poses.copy()

    def state(self) -> np.ndarray:
        """PettingZoo's global state: the traffic state, float64 (2, 4)."""
        self._check_reset("state()")
        return self._poses.copy()

    @property
    def active(self) -> np.ndarray:
        self._check_reset("active")
        return self._active.copy()

    @property
    def step_count(self) -> int:
        self._check_reset("step_count")
        return self._step

    @property
    def car_routes(self) -> list[np.ndarray]:
        self._check_reset("car_routes")
        return list(self._routes)

    @property
    def results(self) -> dict[str, str | None]:
        self._check_reset("results")
        return dict(zip(AGENTS, self._results))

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
        return self._renderer.draw(self._poses, self._active, self._step * self.config.dt, labels=labels)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def start_route_index(pose: np.ndarray, route: np.ndarray) -> int:
    """The route index of a car starting at ``pose``: every gate up to the route point nearest to
    it counts as passed, so that a car placed by hand on the ring or its exit lane aims ahead
    instead of back at the far end of its entry lane (for a car on its entry lane this is the
    same as passing the gates from the route's start)."""
    nearest = int(np.argmin(np.hypot(route[:, 0] - pose[0], route[:, 1] - pose[1])))
    return int(advance_route(pose[0], pose[1], route, nearest))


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


def parallel_env(
    render_mode: str | None = None, config: RoundaboutConfig | dict | None = None
) -> RoundaboutParallelEnv:
    """The PettingZoo ParallelEnv of the roundabout game."""
    return RoundaboutParallelEnv(render_mode=render_mode, config=config)


def raw_env(render_mode: str | None = None, config: RoundaboutConfig | dict | None = None):
    """The AEC form, made with PettingZoo's own converter."""
    return parallel_to_aec(parallel_env(render_mode=render_mode, config=config))


env = raw_env
