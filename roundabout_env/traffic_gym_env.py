"""The single-agent Gymnasium view of continuous traffic: ``roundabout_env/RoundaboutTraffic-v0``,
one ego car among a stream of cars driven by the drivers of the mix (as highway-env's
``roundabout-v0`` puts one ego among rule-based cars, here among game-theoretic ones)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .arrivals import AGENT, DEFAULT_MIX, coerce_arrivals
from .env import validate_action
from .episode_rules import RESULT_DEADLOCK, RESULT_NAMES, RESULT_TIMEOUT
from .rendering import RENDER_MODES
from .traffic import TrafficSim
from .traffic_env import (
    OBSERVED_CARS,
    TRAFFIC_RENDER_FPS,
    TrafficObserver,
    TrafficRendering,
    check_observed,
    check_render_mode,
)

#: The Gymnasium view's defaults: 300 veh/h on every arm for five minutes, the issue's mix.
DEFAULT_ARRIVALS = {"flow": 300.0, "duration": 300.0, "mix": DEFAULT_MIX}


class TrafficGymEnv(gym.Env):
    """``gymnasium.make("roundabout_env/RoundaboutTraffic-v0", arrivals=..., config=..., observed=8,
    warmup=30.0)``.

    The run is :class:`roundabout_env.traffic.TrafficSim` (default: 300 veh/h per arm, five
    minutes, the mix level-1 40 %, level-2 30 %, adaptive 20 %, gap-acceptance 10 %). The ego is
    the first vehicle to arrive ``warmup`` seconds or more after the start (so that it enters
    among traffic), on that vehicle's arm and route; ``reset`` runs the traffic until the ego's
    car is on the road. ``reset(seed=s)`` is run ``s`` (its arrivals and drivers); without a
    seed the run seed is drawn from ``np_random``.

    Action ``Discrete(6)``; observation a float32 Box of 25 + 14·(observed − 1) values, the ego's
    ego-centric vector with its ``observed`` nearest other cars, nearest first, each slot with a
    presence flag and all zeros when empty (:mod:`roundabout_env.observations`); reward the
    paper's R = wᵀΦ of the ego's car against every car on the road. ``terminated`` when the ego
    reaches its objective, collides or leaves the road; ``truncated`` when it is removed as stuck
    (``stuck_timeout``) or the run ends. ``info``: ``vehicle`` (the ego's index in the run),
    ``time`` [s], ``features`` float64 (6,), ``waiting`` (cars queued off the road), and at the
    end ``result`` (a name of ``roundabout_env.RESULT_NAMES``).

    ``render_mode``: None, "rgb_array" (``render()`` returns a uint8 (600, 600, 3) frame, off
    screen) or "human" (a pygame window, updated at every reset and step); the ego is the blue
    car, the other drivers of the mix in their colours
    (:class:`roundabout_env.traffic_env.TrafficRendering`).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": TRAFFIC_RENDER_FPS}

    def __init__(
        self,
        arrivals=None,
        config=None,
        observed: int = OBSERVED_CARS,
        warmup: float = 30.0,
        render_mode=None,
    ):
        self.render_mode = check_render_mode(render_mode)
        arrivals = coerce_arrivals(DEFAULT_ARRIVALS if arrivals is None else arrivals)
        if AGENT in arrivals.driver_names:
            raise ValueError(
                f"ArrivalConfig.mix {arrivals.mix!r} holds 'agent': in the Gymnasium view the ego is the one "
                "agent and every other car has a driver; remove it (or use the PettingZoo traffic env)"
            )
        if (
            isinstance(warmup, bool)
            or not isinstance(warmup, (int, float))
            or not 0.0 <= warmup < arrivals.duration
        ):
            raise ValueError(
                f"warmup must be a time in [0, duration = {arrivals.duration:g}) s, got {warmup!r}"
            )
        self.warmup = float(warmup)
        self.sim = TrafficSim(arrivals, config)
        self.arrivals, self.config = self.sim.arrivals, self.sim.config
        self.observer = TrafficObserver(self.sim, check_observed(observed))
        self.rendering = TrafficRendering(
            self.sim, render_mode, agent_label="ego", fps=self.metadata["render_fps"]
        )
        self.observation_space = self.observer.space
        self.action_space = gym.spaces.Discrete(self.config.n_actions)
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        run = seed if seed is not None else int(self.np_random.integers(2**31))
        self.sim.reset(run, ego_after=self.warmup)
        ego = self.sim.ego
        if ego is None:
            raise RuntimeError(
                f"run {run}: no car arrives after warmup = {self.warmup:g} s within duration = "
                f"{self.arrivals.duration:g} s; lower warmup or raise duration or flow"
            )
        self._ego = self.sim.vehicles[ego]
        while self._ego.entered is None and not self.sim.done:
            self.sim.step({})
        if self._ego.entered is None:
            raise RuntimeError(f"run {run}: the ego (vehicle {ego}) never entered the road; raise duration")
        self._done = False
        self.rendering.reset()
        return self._observation(), {**self._info(np.zeros(6)), "run_seed": run}

    def _observation(self) -> np.ndarray:
        return self.observer.rows()[self._ego.row].copy()

    def _info(self, features: np.ndarray) -> dict:
        return {
            "vehicle": self._ego.index,
            "time": self.sim.time,
            "features": features,
            "waiting": self.sim.waiting(),
        }

    def step(self, action):
        if self._done:
            raise RuntimeError(
                "step() called on a finished episode (or before reset()); call env.reset() first"
            )
        row = self._ego.row
        self.sim.step({row: validate_action(action, "the ego", self.config.n_actions)}, admit=False)
        observation = self._observation()  # where it ended, before a new car may take its row
        reward = float(self.sim.rewards[row])
        info = self._info(self.sim.phi[row].copy())
        self.sim.admit()
        result = self._ego.result
        if result is None:
            observation = self._observation()  # with the cars that entered in this step
        truncated = result is not None and RESULT_NAMES.index(result) in (RESULT_DEADLOCK, RESULT_TIMEOUT)
        terminated = result is not None and not truncated
        self._done = terminated or truncated
        if self._done:
            info["result"] = result
        self.rendering.stepped()
        return observation, reward, terminated, truncated, info

    def render(self):
        """A uint8 (600, 600, 3) frame of the road now ("rgb_array"), None otherwise."""
        return self.rendering.frame()

    def close(self):
        self.rendering.close()
