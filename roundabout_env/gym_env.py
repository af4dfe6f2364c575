"""The single-agent Gymnasium view: car_0 is yours, car_1 is driven by a policy."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

import gymnasium as gym

from .config import RoundaboutConfig
from .env import AGENTS, RoundaboutParallelEnv, validate_action
from .seeds import encounter_seeds

EGO, OPPONENT = AGENTS


POLICY_PROVIDERS = "roundabout_env.policy_makers"
"""The entry-point group of policy providers: callables ``make(name) -> policy``. The package's own
drivers register ``agents.registry:make_policy`` there (pyproject.toml), so this module resolves a
policy name without importing any driver code itself (docs/design.md section 3)."""


def resolve_policy(policy):
    """A policy object as given; a ``"module:attr"`` entry point (a policy class or factory,
    called with no arguments); or a registered policy name, made by the installed provider."""
    if isinstance(policy, str):
        if ":" in policy and not policy.startswith("sb3:"):
            return _check_policy_object(load_entry_point(policy)(), policy)
        providers = entry_points(group=POLICY_PROVIDERS)
        if not providers:
            raise ValueError(
                f"opponent={policy!r} is a policy name, but no policy provider is installed (entry-point "
                f"group {POLICY_PROVIDERS!r}); install roundabout-env with its drivers, or pass a policy "
                "object or a 'module:attr' entry point"
            )
        make = sorted(providers, key=lambda provider: provider.name)[0].load()
        return make(policy)
    return _check_policy_object(policy, policy)


def load_entry_point(spec: str):
    """The object named by ``"package.module:attr"`` (Gymnasium's entry-point form)."""
    module_name, _, attr = spec.partition(":")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"cannot load policy entry point {spec!r} ('module:attr'): {error}") from error


def _check_policy_object(policy, given):
    if not (callable(getattr(policy, "reset", None)) and callable(getattr(policy, "act", None))):
        raise TypeError(
            "opponent must be a policy name, a 'module:attr' entry point or an object with "
            f"reset(agent, config, seed=None) and act(observation, info) -> int, got {given!r}"
        )
    return policy


class RoundaboutGymEnv(gym.Env):
    """``gymnasium.make("roundabout_env/Roundabout-v0", opponent=..., render_mode=..., config=...)``.

    You drive car_0; ``opponent`` (a policy name such as "mixed", "level1", "level2",
    "adaptive", or any object with ``reset(agent, config, seed=None)`` and
    ``act(observation, info) -> int``) drives car_1. The default "mixed" opponent is the
    paper's test opponent: a level-k driver whose type (level-1 or level-2, probability 1/2) is
    drawn from the reset seed. ``reset(seed=s)`` is encounter ``s`` of ``agents.run_episode``,
    ``roundabout reproduce`` and ``roundabout tournament`` (same scenario, same opponent seed).

    Action, observation and reward are car_0's in :class:`RoundaboutParallelEnv` (``Discrete(6)``,
    a float32 Box of 25, R = wᵀΦ). The episode ends when car_0's does: ``terminated`` when it
    collides, leaves the road or reaches its objective, ``truncated`` at the step limit or on
    deadlock. When car_0 reaches its objective first, the opponent drives on alone to the end, so
    that ``info["outcome"]`` is the encounter's outcome (success, collision, off_road, marking,
    deadlock, timeout) by the paper's definition. ``info["result"]`` is car_0's own result.
    """

    metadata = RoundaboutParallelEnv.metadata

    def __init__(
        self, opponent="mixed", render_mode: str | None = None, config: RoundaboutConfig | dict | None = None
    ):
        self.parallel = RoundaboutParallelEnv(render_mode=render_mode, config=config)
        self.config = self.parallel.config
        self.render_mode = render_mode
        self.opponent = resolve_policy(opponent)
        self.observation_space = self.parallel.observation_space(EGO)
        self.action_space = self.parallel.action_space(EGO)
        self._opponent_view = None
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start encounter ``seed``, the same one ``agents.run_episode`` plays for that seed with
        ``car_1 = opponent`` (the rule: :func:`roundabout_env.seeds.encounter_seeds`).

        Without a seed, the encounter seed is drawn from ``np_random``, so that unseeded resets
        after ``reset(seed=s)`` play new encounters, the same ones every time after ``s``. The
        reset info holds it as ``"encounter_seed"`` (int), to replay the encounter by its seed.
        """
        # A rejected reset (bad options) must leave the generator as it was.
        saved = (self._np_random, self._np_random_seed)
        saved_state = None if self._np_random is None else self._np_random.bit_generator.state
        super().reset(seed=seed)
        encounter = seed if seed is not None else int(self.np_random.integers(2**31))
        try:
            observations, infos = self.parallel.reset(seed=encounter, options=options)
        except Exception:
            self._np_random, self._np_random_seed = saved
            if saved_state is not None:
                self._np_random.bit_generator.state = saved_state
            raise
        self.opponent.reset(
            OPPONENT, self.config, seed=encounter_seeds(encounter).policies[AGENTS.index(OPPONENT)]
        )
        self._opponent_view = (observations[OPPONENT], infos[OPPONENT])
        self._done = False
        return observations[EGO], {**infos[EGO], "encounter_seed": encounter}

    def _opponent_action(self) -> dict:
        if OPPONENT not in self.parallel.agents:
            return {}
        observation, info = self._opponent_view
        return {OPPONENT: self.opponent.act(observation, info)}

    def step(self, action):
        if self._done:
            raise RuntimeError(
                "step() called on a finished episode (or before reset()); call env.reset() first"
            )
        actions = {EGO: validate_action(action, EGO, self.config.n_actions), **self._opponent_action()}
        observations, rewards, terminations, truncations, infos = self.parallel.step(actions)
        if OPPONENT in observations:
            self._opponent_view = (observations[OPPONENT], infos[OPPONENT])
        info = infos[EGO]
        self._done = terminations[EGO] or truncations[EGO]
        if self._done:
            info["outcome"] = self._finish_episode()
        return observations[EGO], rewards[EGO], terminations[EGO], truncations[EGO], info

    def _finish_episode(self) -> str:
        """The encounter's outcome once car_0 is done; the opponent drives on alone if that is
        needed to know it (car_0 reached its objective while car_1 is still on the road)."""
        if self.parallel.results[EGO] == "objective":
            while self.parallel.agents:
                observations, _, _, _, infos = self.parallel.step(self._opponent_action())
                if OPPONENT in observations:
                    self._opponent_view = (observations[OPPONENT], infos[OPPONENT])
        if self.parallel.outcome is not None:
            return self.parallel.outcome
        # car_0 left the road while car_1 drives on: no later event can change the outcome.
        return "off_road"

    def render(self):
        """The parallel env's frame, the cars labelled "agent" and the opponent policy's name."""
        return self.parallel.render(
            labels={EGO: "agent", OPPONENT: getattr(self.opponent, "name", type(self.opponent).__name__)}
        )

    def close(self):
        self.parallel.close()
