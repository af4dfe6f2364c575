"""The single-agent Gymnasium view: car_0 is yours, car_1 .. car_{N-1} are driven by policies."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

import gymnasium as gym
import numpy as np

from .config import RoundaboutConfig
from .env import RoundaboutParallelEnv, validate_action
from .episode_rules import OUTCOMES, outcome_may_change, outcome_once_car_0_left, result_codes
from .names import AGENTS
from .seeds import encounter_seeds

#: The car you drive, and (with the default two cars) the one the opponent policy drives.
EGO, OPPONENT = AGENTS


POLICY_PROVIDERS = "roundabout_env.policy_makers"
"""The entry-point group of policy providers: callables ``make(name) -> policy``. The package's own
drivers register ``agents.registry:make_policy`` there (pyproject.toml), so this module resolves a
policy name without importing any driver code itself (docs/design.md section 3)."""


def is_entry_point(text: str) -> bool:
    """Whether a policy given as a string is a ``"module:attr"`` entry point rather than a policy
    name or a spec of the provider (``"quantal:k=2"``, ``"sb3:PATH"``: a ``=`` after the colon)."""
    module, colon, attr = text.partition(":")
    return bool(colon) and "=" not in attr and module != "sb3"


def resolve_policy(policy):
    """A policy object as given; a ``"module:attr"`` entry point (a policy class or factory,
    called with no arguments); or a registered policy name or spec (``"quantal:k=2"``), made by
    the installed provider."""
    if isinstance(policy, str):
        if is_entry_point(policy):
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

    With ``config={"n_cars": N}`` the other cars car_1 .. car_{N-1} are driven by one fresh
    policy each: a name or ``"module:attr"`` entry point is made once per other car; a sequence
    of N − 1 policies (names, entry points or objects) gives each its own; a single policy
    object can drive only the one other car of N = 2. Car k's policy is reset with the k-th
    policy seed of :func:`roundabout_env.seeds.encounter_seeds` (N words), so car_1's seed is the
    same for every N. With N = 1 there is no other car and ``opponent`` is not used.

    Action, observation and reward are car_0's in :class:`RoundaboutParallelEnv` (``Discrete(6)``,
    a float32 Box of 25 values for N ≤ 2, 25 + 14·(N − 2) for N > 2; R = wᵀΦ). The episode ends
    when car_0's does: ``terminated`` when it collides, leaves the road or reaches its objective,
    ``truncated`` at the step limit or on deadlock. When car_0 is done while other cars are on
    the road, they drive on alone as long as that can change the outcome (car_0 reached its
    objective; or car_0 left the road and two or more cars remain, who could still collide), so
    that ``info["outcome"]`` is the encounter's outcome (success, collision, off_road, marking,
    deadlock, timeout) by the paper's definition. ``info["result"]`` is car_0's own result (one of
    ``CAR_RESULTS``). Both are names (strings) and only in the info of the step that ends the
    episode; the other keys are car_0's info of the parallel env.
    """

    metadata = RoundaboutParallelEnv.metadata

    def __init__(
        self, opponent="mixed", render_mode: str | None = None, config: RoundaboutConfig | dict | None = None
    ):
        self.parallel = RoundaboutParallelEnv(render_mode=render_mode, config=config)
        self.config = self.parallel.config
        self.render_mode = render_mode
        self._others = self.parallel.possible_agents[1:]
        self.opponents = self._resolve_opponents(opponent)
        #: The policy of car_1 (None with a single car).
        self.opponent = self.opponents[0] if self.opponents else None
        self.observation_space = self.parallel.observation_space(EGO)
        self.action_space = self.parallel.action_space(EGO)
        self._views: dict = {}
        self._done = True

    def _resolve_opponents(self, opponent) -> list:
        """One policy per other car (see the class docstring), or a ValueError/TypeError naming
        what was given and what is allowed."""
        count = len(self._others)
        if isinstance(opponent, (list, tuple)):
            if len(opponent) != count:
                raise ValueError(
                    f"opponent is a sequence of {len(opponent)} policies, but there are {count} other "
                    f"car(s) ({self._others}, n_cars = {self.config.n_cars}); give one per other car"
                )
            return [resolve_policy(policy) for policy in opponent]
        if isinstance(opponent, str):
            made = [resolve_policy(opponent) for _ in range(max(count, 1))]  # checked with no other car too
            return made[:count]
        if count > 1:
            raise ValueError(
                f"a single policy object cannot drive the {count} other cars of "
                f"n_cars = {self.config.n_cars} (each needs its own); pass a policy name, a "
                f"'module:attr' entry point, or a sequence of {count} policies"
            )
        return [resolve_policy(opponent)] if count else []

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
        policy_seeds = encounter_seeds(encounter, self.config.n_cars).policies
        for k, (agent, policy) in enumerate(zip(self._others, self.opponents), start=1):
            policy.reset(agent, self.config, seed=policy_seeds[k])
        self._views = {agent: (observations[agent], infos[agent]) for agent in self._others}
        self._done = False
        return observations[EGO], {**_driving_info(infos[EGO]), "encounter_seed": encounter}

    def _opponent_actions(self) -> dict:
        """The action of every other car still on the road, from its policy and last view."""
        return {
            agent: policy.act(*self._views[agent])
            for agent, policy in zip(self._others, self.opponents)
            if agent in self.parallel.agents
        }

    def _step_parallel(self, actions: dict):
        observations, rewards, terminations, truncations, infos = self.parallel.step(actions)
        for agent in self._others:
            if agent in observations:
                self._views[agent] = (observations[agent], infos[agent])
        return observations, rewards, terminations, truncations, infos

    def step(self, action):
        if self._done:
            raise RuntimeError(
                "step() called on a finished episode (or before reset()); call env.reset() first"
            )
        actions = {EGO: validate_action(action, EGO, self.config.n_actions), **self._opponent_actions()}
        observations, rewards, terminations, truncations, infos = self._step_parallel(actions)
        info = _driving_info(infos[EGO])
        self._done = terminations[EGO] or truncations[EGO]
        if self._done:
            info["result"] = self.parallel.results[EGO]
            info["outcome"] = self._finish_episode()
        return observations[EGO], rewards[EGO], terminations[EGO], truncations[EGO], info

    def _outcome_may_change(self) -> bool:
        """Whether the cars still on the road could change the encounter's outcome, car_0 done
        (:func:`roundabout_env.episode_rules.outcome_may_change`)."""
        active = np.array([agent in self.parallel.agents for agent in self.parallel.possible_agents])
        return outcome_may_change(self._result_codes(), active)

    def _result_codes(self) -> np.ndarray:
        """The result code of every car (:mod:`roundabout_env.episode_rules`), car_0 first."""
        return result_codes(self.parallel.results[agent] for agent in self.parallel.possible_agents)

    def _finish_episode(self) -> str:
        """The encounter's outcome once car_0 is done; the other cars drive on alone while that
        can change it."""
        while self.parallel.agents and self._outcome_may_change():
            self._step_parallel(self._opponent_actions())
        if self.parallel.outcome is not None:
            return self.parallel.outcome
        return OUTCOMES[outcome_once_car_0_left(self._result_codes())]

    def render(self):
        """The parallel env's frame, the cars labelled "agent" and their policies' names."""
        labels = {EGO: "agent"}
        for agent, policy in zip(self._others, self.opponents):
            labels[agent] = getattr(policy, "name", type(policy).__name__)
        return self.parallel.render(labels=labels)

    def close(self):
        self.parallel.close()


def _driving_info(info: dict) -> dict:
    """Car_0's parallel-env info without its numeric ``result`` and ``outcome`` codes: this view
    gives both by name, once, when the episode ends."""
    info = dict(info)
    del info["result"], info["outcome"]
    return info
