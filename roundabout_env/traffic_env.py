"""Continuous traffic as a PettingZoo ParallelEnv: agents join as their cars enter the road and
leave as they leave it (:class:`TrafficParallelEnv`).

The run is :class:`roundabout_env.traffic.TrafficSim`. Vehicle v is the agent ``"car_v"``
(numbered by arrival), a name used for that vehicle only; ``possible_agents`` is every name a run
can have (``ArrivalConfig.vehicle_limit``). Cars whose driver in the mix is ``"agent"`` are the
agents; the other cars are driven by their drivers inside the env. While no agent is on the
road the env steps on by itself until one enters (or the run ends), so ``env.agents`` is empty
only at the end.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .arrivals import AGENT, coerce_arrivals
from .env import validate_action
from .episode_rules import RESULT_DEADLOCK, RESULT_NAMES, RESULT_NONE, RESULT_TIMEOUT
from .global_state import STATE_SLOT_SIZE, global_state, state_space
from .observations import build_observations, observation_size
from .observations import observation_space as car_observation_space
from .rendering import CAR_COLOURS, RENDER_MODES, RoundaboutRenderer
from .traffic import TrafficSim

#: The nearest other cars an observation holds by default.
OBSERVED_CARS = 8
#: Frames per second of the traffic envs' "human" mode and of their videos: one frame per step of
#: the default Δt = 0.25 s, real time (as the encounter envs).
TRAFFIC_RENDER_FPS = 4


def check_observed(observed: int) -> int:
    """``observed`` (the other cars an observation holds) as an int in [1, 31], or a ValueError."""
    if isinstance(observed, bool) or not isinstance(observed, (int, np.integer)) or not 1 <= observed <= 31:
        raise ValueError(
            "observed (the nearest other cars an observation holds) must be an int in [1, 31], "
            f"got {observed!r}"
        )
    return int(observed)


class TrafficObserver:
    """Observations of cars in continuous traffic: a car's ego-centric vector of
    :mod:`roundabout_env.observations` with its ``observed`` nearest other cars (slots nearest
    first, each with a presence flag; empty slots all zeros), 25 + 14·(observed − 1) values, in the
    Box of an encounter of observed + 1 cars."""

    def __init__(self, sim: TrafficSim, observed: int):
        self.sim = sim
        self.size = observation_size(observed + 1)
        self.space = car_observation_space(sim.config.replace(n_cars=observed + 1))
        self._rows = np.empty((sim.capacity, observation_size(sim.capacity)), dtype=np.float32)

    def rows(self) -> np.ndarray:
        """Every row's observation now, float32 (C, size) (rows without a car: meaningless)."""
        t = self.sim.traffic
        build_observations(
            t.poses[0],
            t.active[0],
            t.routes[0],
            t.route_index[0],
            t.route_length[0],
            t.exit_arm[0],
            self._rows,
        )
        return self._rows[:, : self.size]


def check_render_mode(render_mode):
    """``render_mode`` if it is None, "rgb_array" or "human", else a ValueError naming them."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {list(RENDER_MODES)} or None, got {render_mode!r}")
    return render_mode


class TrafficRendering:
    """The frames of a run of continuous traffic (:class:`~roundabout_env.traffic.TrafficSim`),
    drawn by :meth:`roundabout_env.rendering.RoundaboutRenderer.draw_traffic` (made on the first
    frame, so that pygame is needed only when something is drawn).

    Each car is coloured by its driver: ``"agent"`` cars (the agents, or the Gymnasium view's
    ego) blue, the mix's other drivers red, teal, purple, amber, pink, brown, cyan in the mix's
    order (CAR_COLOURS[1:], cycled beyond seven drivers); its vehicle number on its body. The
    panel at the top right holds the time, the cars on the road and waiting, and one line per
    driver with its cars on the road, in its colour; each arm's queue off the road is drawn
    beside its entry lane.

    Args:
        sim: the run.
        render_mode: None (no frames), "rgb_array" or "human" (a pygame window).
        agent_label: the name of the ``"agent"`` cars in the legend ("ego" in the Gymnasium view).
        fps: the frames per second of the "human" window [1/s].
        size: (width, height) of a frame [px].

    Raises:
        ValueError: another render_mode.
    """

    def __init__(
        self,
        sim: TrafficSim,
        render_mode=None,
        agent_label: str = AGENT,
        fps: float = TRAFFIC_RENDER_FPS,
        size=(600, 600),
    ):
        self.sim, self.mode, self.agent_label = sim, check_render_mode(render_mode), agent_label
        self.fps, self.size = fps, tuple(size)
        others = [name for name in sim.driver_names if name != AGENT]
        #: each driver's colour index (CAR_COLOURS), in the order of ``sim.driver_names``
        self.driver_colours = np.array(
            [
                0 if name == AGENT else 1 + others.index(name) % (len(CAR_COLOURS) - 1)
                for name in sim.driver_names
            ]
        )
        self._renderer = None

    def frame(self):
        """The run now: a uint8 (height, width, 3) frame ("rgb_array"), None ("human": the window
        shows it; or no render_mode: a warning, as Gymnasium's envs do)."""
        if self.mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        sim = self.sim
        if not sim.has_reset:
            raise RuntimeError("render() before reset(); call env.reset() first")
        if self._renderer is None:
            self._renderer = RoundaboutRenderer(sim.model, mode=self.mode, fps=self.fps, size=self.size)
        t = sim.traffic
        active = t.active[0]
        drivers = np.where(active, sim.row_driver, 0)
        on_road = np.bincount(drivers[active], minlength=len(sim.driver_names))
        legend = [(None, f"{int(active.sum())} on the road, {sim.waiting()} waiting")]
        for d in sorted(range(len(sim.driver_names)), key=lambda d: sim.driver_names[d] != AGENT):
            name = sim.driver_names[d]  # the agents first, then the mix in its order
            if name == AGENT and AGENT not in sim.arrivals.driver_names and sim.ego is None:
                continue  # no agent car in this run
            label = self.agent_label if name == AGENT else name
            legend.append((int(self.driver_colours[d]), f"{label}: {int(on_road[d])}"))
        return self._renderer.draw_traffic(
            t.poses[0],
            active,
            sim.time,
            self.driver_colours[drivers],
            np.where(active, sim.row_vehicle, -1),
            legend=legend,
            queues=[len(queue) for queue in sim.queues],
        )

    def reset(self) -> None:
        """Forget the trails (a new run); in "human" mode, show its first frame."""
        if self._renderer is not None:
            self._renderer.reset()
        self.stepped()

    def stepped(self) -> None:
        """After a step: in "human" mode, show the frame."""
        if self.mode == "human":
            self.frame()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class TrafficParallelEnv(ParallelEnv):
    """``roundabout_env.traffic_env.traffic_parallel_env(arrivals=..., config=..., observed=8,
    render_mode=None)``.

    Args:
        arrivals: an :class:`~roundabout_env.arrivals.ArrivalConfig` or a dict of overrides; its
            mix must hold ``"agent"`` (default here: every car an agent, ``(("agent", 1.0),)``).
        config: the road (a RoundaboutConfig or dict; n_cars and max_steps come from ``arrivals``).
        observed: the nearest other cars in an observation (1 to 31; default 8).
        render_mode: None, "rgb_array" (``render()`` returns a uint8 (600, 600, 3) frame, off
            screen) or "human" (a pygame window, updated at every reset and step); the picture
            is :class:`TrafficRendering`'s.

    Each agent: ``Discrete(6)`` actions, a float32 Box of 25 + 14·(observed − 1) values (the
    encounter's layout, :mod:`roundabout_env.observations`), the paper's reward R = wᵀΦ of its
    car against every car on the road. An agent terminates when its car reaches its objective,
    collides or leaves the road; it is truncated when its car is removed as stuck
    (``stuck_timeout``, result "deadlock") or at the run's end ("timeout"). ``step`` returns
    entries for the agents that acted and for those whose cars entered in that step (reward 0,
    not done). Infos (numbers only): ``vehicle`` (v of car_v), ``entry_arm``, ``exit_arm``,
    ``features`` float64 (6,), ``result`` (a code of ``roundabout_env.RESULT_NAMES``, 0 while
    driving), ``time`` [s].

    Global state, for centralised critics: ``state()`` is a flat float32 vector of 13·V values in
    ``state_space`` (V = ``len(possible_agents)``), one slot per vehicle a run can have, slot v
    (values 13·v .. 13·v + 12) of car_v whoever drives it (an agent or a driver of the mix), in
    the world frame, the layout of the encounter's state (:mod:`roundabout_env.global_state`):

    ==========  =====================================================  ==============
    slot index  meaning (all 0 while car_v waits off the road or after  range
                it has left it)
    ==========  =====================================================  ==============
    0, 1        position x, y [m]                                      ±P
    2, 3        heading cos θ, sin θ                                   [-1, 1]
    4           speed v [m/s]                                          [0, v_max]
    5           route progress: route index / route length             [0, 1]
    6, 7        current route reference point x_r, y_r [m]             ±P
    8..11       objective exit arm, one-hot (east, north, west, south) [0, 1]
    12          1 while car_v is on the road (presence), else 0        [0, 1]
    ==========  =====================================================  ==============

    P is the observations' position bound (:func:`roundabout_env.observations.position_bound`).
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "render_fps": TRAFFIC_RENDER_FPS,
        "name": "roundabout_traffic_v0",
        "is_parallelizable": True,
    }

    def __init__(self, arrivals=None, config=None, observed: int = OBSERVED_CARS, render_mode=None):
        self.render_mode = check_render_mode(render_mode)
        arrivals = coerce_arrivals(arrivals if arrivals is not None else {"mix": ((AGENT, 1.0),)})
        if AGENT not in arrivals.driver_names:
            raise ValueError(
                f"ArrivalConfig.mix {arrivals.mix!r} has no 'agent' share, so no car would be an agent of "
                "this env; add ('agent', share), or run roundabout_env.traffic.TrafficSim for traffic alone"
            )
        self.sim = TrafficSim(arrivals, config)
        self.arrivals, self.config = self.sim.arrivals, self.sim.config
        self.observer = TrafficObserver(self.sim, check_observed(observed))
        self.rendering = TrafficRendering(self.sim, render_mode, fps=self.metadata["render_fps"])
        self.possible_agents = [f"car_{v}" for v in range(self.arrivals.vehicle_limit)]
        self._index = {agent: v for v, agent in enumerate(self.possible_agents)}
        self._action_space = spaces.Discrete(self.config.n_actions)
        self.state_space = state_space(self.config, slots=len(self.possible_agents))
        self.agents: list[str] = []
        self._np_random, self._np_random_seed = seeding.np_random(None)
        self._has_reset = False

    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self.observer.space

    def action_space(self, agent: str) -> spaces.Discrete:
        self._check_agent_name(agent)
        return self._action_space

    def _check_agent_name(self, agent) -> int:
        if agent not in self._index:
            raise ValueError(
                f"unknown agent {agent!r}; agents are car_0 .. car_{len(self.possible_agents) - 1}"
            )
        return self._index[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start run ``seed`` (without a seed: the next seed drawn from the generator of the last
        seeded reset); the env steps on until the first agent's car is on the road. ``options``
        are accepted (PettingZoo passes them) and not used: a run is its arrivals and its seed."""
        if seed is not None or not self._has_reset:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        run = seed if seed is not None else int(self._np_random.integers(2**31))
        self.sim.reset(run)
        self.run_seed = run
        self._has_reset = True
        self.agents = []
        joined = self._step_on()
        self.rendering.reset()
        return self._observe(joined, self._agent_cars()), self._infos(joined, np.zeros((len(joined), 6)))

    def _agent_cars(self) -> dict[str, int]:
        """{agent: row} of the agents' cars on the road."""
        return {f"car_{self.sim.row_vehicle[row]}": row for row in self.sim.agent_rows}

    def _step_on(self) -> list[str]:
        """Step with no actions while no agent is on the road; the agents on the road that are not
        in ``self.agents`` yet join it. Returns them."""
        while not self._agent_cars() and not self.sim.done:
            self.sim.step({})
        joined = [agent for agent in self._agent_cars() if agent not in self.agents]
        self.agents = self.agents + joined
        return joined

    def step(self, actions):
        if not self._has_reset:
            raise RuntimeError("step() used before reset(); call env.reset() first")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict of {{agent: action}} for env.agents, got {type(actions).__name__}"
            )
        for agent in actions:
            self._check_agent_name(agent)
        if not self.agents:
            return {}, {}, {}, {}, {}
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"missing action for agent(s) {missing}; give one for each of env.agents")
        rows = self._agent_cars()
        chosen = {
            rows[agent]: validate_action(actions[agent], agent, self.config.n_actions)
            for agent in self.agents
        }
        acting = list(self.agents)
        self.sim.step(chosen, admit=False)
        phi, reward = self.sim.phi, self.sim.rewards
        observations = self._observe(acting, rows)  # before a new car takes the row of one that left
        infos = self._infos(acting, phi[[rows[agent] for agent in acting]])
        self.sim.admit()
        still = [agent for agent in acting if self.sim.vehicles[self._index[agent]].result is None]
        observations.update(self._observe(still, rows))  # the cars still driving see the new ones
        rewards, terminations, truncations = {}, {}, {}
        for agent in acting:
            vehicle = self.sim.vehicles[self._index[agent]]
            rewards[agent] = float(reward[rows[agent]])
            code = RESULT_NAMES.index(vehicle.result) if vehicle.result is not None else RESULT_NONE
            truncations[agent] = code in (RESULT_DEADLOCK, RESULT_TIMEOUT)
            terminations[agent] = code != RESULT_NONE and not truncations[agent]
        self.agents = [agent for agent in acting if not (terminations[agent] or truncations[agent])]
        joined = self._step_on()
        for agent in joined:
            rewards[agent], terminations[agent], truncations[agent] = 0.0, False, False
        observations.update(self._observe(joined, self._agent_cars()))
        infos.update(self._infos(joined, np.zeros((len(joined), 6))))
        self.rendering.stepped()
        return observations, rewards, terminations, truncations, infos

    def _observe(self, agents, rows: dict) -> dict:
        """Observations of ``agents``, whose cars are (or were, in this step) in ``rows`` {agent: row}."""
        observed = self.observer.rows()
        return {agent: observed[rows[agent]].copy() for agent in agents}

    def _infos(self, agents, features: np.ndarray) -> dict:
        """Infos of ``agents`` with their cars' Φ (len(agents), 6) of the last step."""
        infos = {}
        for agent, phi in zip(agents, features):
            vehicle = self.sim.vehicles[self._index[agent]]
            infos[agent] = {
                "vehicle": vehicle.index,
                "entry_arm": vehicle.entry_arm,
                "exit_arm": vehicle.exit_arm,
                "features": phi.copy(),
                "result": RESULT_NAMES.index(vehicle.result) if vehicle.result is not None else RESULT_NONE,
                "time": self.sim.time,
            }
        return infos

    @property
    def traffic(self):
        """The run's traffic arrays (:class:`roundabout_env.vector_env.VectorTraffic`, one copy of
        C rows; read them, do not write them)."""
        return self.sim.traffic

    def state(self) -> np.ndarray:
        """PettingZoo's global state: a fresh float32 (13·V,) array in ``state_space``, slot v of
        car_v (the class docstring's table)."""
        if not self._has_reset:
            raise RuntimeError("state() used before reset(); call env.reset() first")
        sim = self.sim
        rows = global_state(sim.rows()).reshape(sim.capacity, STATE_SLOT_SIZE)
        slots = np.zeros((len(self.possible_agents), STATE_SLOT_SIZE), dtype=np.float32)
        on_road = sim.traffic.active[0]
        slots[sim.row_vehicle[on_road]] = rows[on_road]
        return slots.reshape(-1)

    def render(self):
        """A uint8 (600, 600, 3) frame of the road now ("rgb_array"), None otherwise
        (:class:`TrafficRendering`)."""
        return self.rendering.frame()

    def close(self):
        self.rendering.close()


def traffic_parallel_env(
    arrivals=None, config=None, observed: int = OBSERVED_CARS, render_mode=None
) -> TrafficParallelEnv:
    """The PettingZoo ParallelEnv of continuous traffic (arguments: :class:`TrafficParallelEnv`)."""
    return TrafficParallelEnv(arrivals=arrivals, config=config, observed=observed, render_mode=render_mode)
