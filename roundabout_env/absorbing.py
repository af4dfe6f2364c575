"""The absorbing view of the parallel env: every car stays an agent until the episode ends.

Cars leave :class:`roundabout_env.RoundaboutParallelEnv` when they finish (PettingZoo's rule, which
``parallel_api_test`` checks). Libraries that batch a fixed set of agents at every step
(BenchMARL, AgileRL, Tianshou, SuperSuit's ``pettingzoo_env_to_vec_env_v1`` into SB3) want every
agent every step instead. ``roundabout_env.parallel_env(absorbing=True)`` (or
``AbsorbingParallelEnv(env)``) gives them that: a car that has finished stays in ``agents`` as an
absorbing agent until the last car finishes, and at every step after its own end it returns

* a zero observation (of the observation space's shape and dtype),
* reward 0.0,
* its own termination and truncation flags of the step it finished, repeated (``done="own"``,
  ``absorbing=True``); or, with ``done="end"`` (``absorbing="end"``), False until the last car
  finishes and its own flags then, so that the episode ends for every agent at once (SuperSuit's
  ``black_death_v3`` does this; Tianshou's ``PettingZooEnv`` needs it, since it ends an episode
  at the first agent it finds done),
* the step's info (the same keys as every info; the shared arrays of the step) with ``features``
  zero and ``result`` its own result code.

Its actions are ignored (give any, or none). When the last car finishes, every agent
is in that step's dicts, done, and ``agents`` becomes empty; ``step`` then returns five empty
dicts, as the env does. This replaces SuperSuit's ``black_death_v3``, whose done test never fires
in SuperSuit 3.11 (issue 254 there). It is not the PettingZoo API (finished agents stay in
``agents``), so ``parallel_api_test`` is for the raw env.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

#: The done conventions of finished cars (module docstring).
DONE_FLAGS = ("own", "end")


class AbsorbingParallelEnv(BaseParallelWrapper):
    """``env`` (a :class:`roundabout_env.RoundaboutParallelEnv`) with finished cars kept as
    absorbing agents; ``done`` one of :data:`DONE_FLAGS` (module docstring)."""

    def __init__(self, env, done: str = "own"):
        if done not in DONE_FLAGS:
            raise ValueError(f"done must be one of {DONE_FLAGS}, got {done!r}")
        super().__init__(env)
        self.done = done
        self.agents: list[str] = []
        self._finished: dict[str, tuple[bool, bool, int]] = {}

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._finished = {}
        return observations, infos

    def step(self, actions):
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict of agent: action, got {type(actions).__name__}")
        if not self.agents:
            return self.env.step(actions)  # the env's checks; five empty dicts after the end
        acting = {agent: action for agent, action in actions.items() if agent not in self._finished}
        observations, rewards, terminations, truncations, infos = self.env.step(acting)
        shared = next(iter(infos.values()))
        for agent in self.possible_agents:
            if agent in observations:
                if terminations[agent] or truncations[agent]:
                    self._finished[agent] = (terminations[agent], truncations[agent], infos[agent]["result"])
                continue
            terminated, truncated, result = self._finished[agent]
            space = self.observation_space(agent)
            observations[agent] = np.zeros(space.shape, dtype=space.dtype)
            rewards[agent] = 0.0
            terminations[agent], truncations[agent] = terminated, truncated
            infos[agent] = {**shared, "features": np.zeros_like(shared["features"]), "result": result}
        self.agents = list(self.possible_agents) if self.env.agents else []
        if self.done == "end" and self.agents:  # nobody is done before the last car is
            terminations = dict.fromkeys(terminations, False)
            truncations = dict.fromkeys(truncations, False)
        order = self.possible_agents
        return tuple(
            {agent: step[agent] for agent in order}
            for step in (observations, rewards, terminations, truncations, infos)
        )
