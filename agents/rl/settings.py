"""What a training run is made of: algorithm, opponent, steps, reward and warm-start settings."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agents.rl.model_file import ALGOS

VEC_ENVS = ("batched", "subproc", "dummy")
OPPONENTS = ("mixed", "level0", "level1", "level2", "adaptive", "random")
SHIPPED_MODELS = {"ppo": "ppo_mixed.zip", "dqn": "dqn_mixed.zip"}
#: Evaluations start from encounter ``settings.seed + EVAL_SEED_OFFSET``, apart from the training ones.
EVAL_SEED_OFFSET = 1_000_003


@dataclass
class TrainSettings:
    """Every knob of a training run (each is a flag of ``roundabout train-rl``)."""

    algo: str = "ppo"
    timesteps: int = 100_000
    opponent: str = "mixed"
    seed: int = 0
    n_envs: int = 64
    vec_env: str = "batched"
    threads: int = 2
    eval_freq: int = 10_000
    eval_episodes: int = 20
    checkpoint_freq: int = 50_000
    learning_rate: float = 1e-4
    gamma: float = 0.99
    net_arch: tuple[int, ...] = (256, 256)
    objective_bonus: float = 500.0
    failure_penalty: float = 1000.0
    reward_scale: float = 0.01
    progress_reward: bool = True
    demo_episodes: int = 100
    teacher: str = "level1"
    demo_epochs: int = 30
    dagger_rounds: int = 3
    progress_bar: bool = True
    verbose: int = 1
    algo_kwargs: dict = field(default_factory=dict)

    @property
    def processes(self) -> int:
        """How many CPUs the run's envs use: the batched opponent's threads, or one worker
        process per env (the warm start's demonstration workers follow it)."""
        return self.threads if self.vec_env == "batched" else self.n_envs

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {list(ALGOS)}, got {self.algo!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {list(VEC_ENVS)}, got {self.vec_env!r}")
        for name in ("timesteps", "n_envs", "eval_episodes", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("eval_freq", "checkpoint_freq", "demo_episodes", "demo_epochs", "dagger_rounds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0 (0: off), got {value!r}")
        if not all(isinstance(n, int) and n > 0 for n in self.net_arch) or not self.net_arch:
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        for name, low, high, allowed in (
            ("gamma", 0.0, 1.0, "a discount factor in (0, 1]"),
            ("learning_rate", 0.0, math.inf, "a number > 0"),
        ):
            value = getattr(self, name)
            number = (
                float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
            )
            if not (low < number <= high):
                raise ValueError(f"{name} must be {allowed}, got {value!r}")
        for name in ("objective_bonus", "failure_penalty", "reward_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
