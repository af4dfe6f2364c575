"""Shared fixtures of the environment tests: the default model and hand-placed environments."""

from __future__ import annotations

import math

import numpy as np
import pytest

import roundabout_env
from roundabout_env import RoundaboutConfig, RoundaboutModel
from roundabout_env.geometry import arm_axes


@pytest.fixture(scope="session")
def model() -> RoundaboutModel:
    """The default model (config, road geometry, compiled tables)."""
    return RoundaboutModel()


@pytest.fixture(scope="session")
def cfg(model) -> RoundaboutConfig:
    return model.config


class Poses:
    """Hand placement of cars, in the geometry's own terms (no magic coordinates)."""

    def __init__(self, config: RoundaboutConfig):
        self.config = config

    def arm(self, arm: int, along: float, lateral: float, heading_offset: float, speed: float = 0.0) -> list:
        """A pose (x, y, θ, v) in arm coordinates: ``along`` the arm's outward axis from the
        centre, ``lateral`` towards its counter-clockwise normal (+: the entry-lane side); the
        heading is measured from the arm's outward direction."""
        u, n = arm_axes(arm)
        x, y = along * u + lateral * n
        return [float(x), float(y), arm * math.pi / 2 + heading_offset, float(speed)]

    def entry(self, arm: int, distance: float, speed: float = 0.0) -> list:
        """On ``arm``'s entry-lane centre line, ``distance`` beyond the ring's outer radius, heading in."""
        return self.arm(arm, self.config.outer_radius + distance, self.config.lane_width / 2, math.pi, speed)

    def exit(self, arm: int, distance: float, speed: float = 0.0) -> list:
        """On ``arm``'s exit-lane centre line, ``distance`` beyond the ring's outer radius, heading out."""
        return self.arm(arm, self.config.outer_radius + distance, -self.config.lane_width / 2, 0.0, speed)

    def ring(
        self, angle: float, radius: float | None = None, speed: float = 0.0, clockwise: bool = False
    ) -> list:
        """On the ring at polar ``angle`` [rad] (default radius: the ring's centre line), heading
        along the circulation (counter-clockwise), or against it."""
        cfg = self.config
        r = cfg.island_radius + cfg.ring_width / 2 if radius is None else radius
        heading = angle + (-math.pi / 2 if clockwise else math.pi / 2)
        return [r * math.cos(angle), r * math.sin(angle), heading, float(speed)]


@pytest.fixture(scope="session")
def place(cfg) -> Poses:
    return Poses(cfg)


@pytest.fixture
def placed_env():
    """Factory: a parallel env reset with cars placed by hand; returns (env, observations, infos).
    ``allow_invalid_start=True`` for a test that starts the cars off the road, off their routes or
    in a collision on purpose."""

    def make(cars, routes, config=None, seed=0, allow_invalid_start=False):
        env = roundabout_env.parallel_env(config=config)
        options = {
            "initial_state": [list(p) for p in cars],
            "routes": [tuple(r) for r in routes],
            "allow_invalid_start": allow_invalid_start,
        }
        observations, infos = env.reset(seed=seed, options=options)
        return env, observations, infos

    return make


@pytest.fixture(scope="session")
def assert_same():
    """assert_same(a, b): two nested results (dicts, lists, arrays, numbers) are identical."""
    return _assert_tree_equal


def _assert_tree_equal(a, b, path="result"):
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a)} != {set(b)}"
        for key in a:
            _assert_tree_equal(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), f"{path}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_tree_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
        assert np.asarray(a).dtype == np.asarray(b).dtype, path
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


@pytest.fixture(scope="session")
def selfplay_model(tmp_path_factory):
    """Factory: ``make(config=None)`` is the path of a small self-play actor file for that
    RoundaboutConfig (a dict of fields or None; one hidden layer of 32, torch seed 0, written by
    ``agents.rl.selfplay_policy.save_actor`` as ``benchmarks/marl_selfplay.py`` writes it), made
    once per session and config; its last layer's weights are scaled ×20 so that its greedy
    action changes with the observation (unscaled, it brakes in most states)."""
    made = {}

    def make(config: dict | None = None):
        torch = pytest.importorskip("torch", reason="the self-play actor is a torch network (the rl extra)")
        from agents.rl.selfplay_policy import SelfPlayActor, save_actor

        config = roundabout_env.parallel_env(config=config).config
        key = config.config_hash()
        if key not in made:
            torch.manual_seed(0)
            actor = SelfPlayActor(config, (32,))
            with torch.no_grad():
                actor.net[-1].weight.mul_(20.0)
            folder = tmp_path_factory.mktemp("selfplay")
            made[key] = save_actor(
                folder / f"selfplay_{key}.pt", actor, config, {"settings": {"note": "test"}}
            )
        return made[key]

    return make
