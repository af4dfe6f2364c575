"""What a training run is made of: algorithm, env (an encounter or continuous traffic), opponent,
steps, reward and warm-start settings.

Each field with a help text is a flag of ``roundabout train-rl`` (its name, default and help are
generated from the field by :mod:`agents.dataclass_options`)."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field

from agents.dataclass_options import option
from agents.rl.model_file import ALGOS
from roundabout_env.arrivals import DEFAULT_MIX, ArrivalConfig, parse_mix
from roundabout_env.traffic_gym_env import DEFAULT_ARRIVALS, TrafficGymEnv

VEC_ENVS = ("batched", "subproc", "dummy")
#: What the network drives (``--env``): car_0 of an encounter of ``roundabout_env/Roundabout-v0``
#: against ``--opponent``, or the ego of ``roundabout_env/RoundaboutTraffic-v0`` among a stream of
#: cars of ``--traffic-mix`` arriving at ``--traffic-flow``.
TRAIN_ENVS = ("encounter", "traffic")
#: The policies a run trains against (``--opponent``) and imitates (``--teacher``): the exact
#: drivers, and the distilled level-k ones (no search: many times faster to train against).
OPPONENTS = (
    "mixed",
    "level0",
    "level1",
    "level2",
    "adaptive",
    "random",
    "explicit-mixed",
    "explicit-level0",
    "explicit-level1",
    "explicit-level2",
)
#: Evaluations start from encounter ``settings.seed + EVAL_SEED_OFFSET``, apart from the training ones.
EVAL_SEED_OFFSET = 1_000_003


def parse_layers(text: str) -> tuple[int, ...]:
    """``--net-arch``: comma-separated hidden layer sizes ("256,256") as a tuple of ints >= 1."""
    try:
        layers = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--net-arch must be comma-separated layer sizes such as 64,64, got {text!r}"
        ) from None
    if not layers or min(layers) < 1:
        raise argparse.ArgumentTypeError(f"--net-arch layer sizes must be >= 1, got {text!r}")
    return layers


@dataclass
class TrainSettings:
    """Every knob of a training run (each with a help text is a flag of ``roundabout train-rl``)."""

    algo: str = option("ppo", "stable-baselines3 algorithm", choices=ALGOS)
    timesteps: int = option(100_000, "environment steps to train for")
    env: str = option(
        "encounter",
        "encounter: car_0 of roundabout_env/Roundabout-v0 against --opponent; traffic: the ego of "
        "roundabout_env/RoundaboutTraffic-v0 among cars of --traffic-mix arriving at --traffic-flow (needs "
        "--vec-env dummy or subproc and --demo-episodes 0: the batched vector env and the warm start are "
        "the encounter's)",
        choices=TRAIN_ENVS,
    )
    traffic_flow: float = option(
        DEFAULT_ARRIVALS["flow"],
        "--env traffic: vehicles per hour arriving on each arm",
        metavar="VEH_PER_H_PER_ARM",
    )
    traffic_mix: str = option(
        ",".join(f"{name}={share:g}" for name, share in DEFAULT_MIX),
        "--env traffic: the other cars' drivers and their shares, NAME=SHARE,... as roundabout traffic --mix",
        metavar="MIX",
    )
    opponent: str = option("mixed", "policy driving car_1 (--env encounter)", choices=OPPONENTS)
    seed: int = option(0, "seed of the algorithm and of the training envs")
    n_envs: int = option(64, "parallel envs: copies of the batched vector env, or worker processes (subproc)")
    vec_env: str = option(
        "batched",
        "batched: all copies in one process, stepped together (roundabout_env.vector_env) with a "
        "batched opponent; subproc: SB3 SubprocVecEnv workers; dummy: SB3 DummyVecEnv",
        choices=VEC_ENVS,
    )
    threads: int = option(2, "numba threads of the batched opponent (--vec-env batched)")
    eval_freq: int = option(10_000, "evaluate every this many steps (0: never)")
    eval_episodes: int = option(
        20,
        "episodes per evaluation: the same encounters at every evaluation, derived from --seed and apart "
        "from the training ones",
    )
    checkpoint_freq: int = option(50_000, "save a checkpoint every this many steps (0: never)")
    learning_rate: float = option(1e-4, "optimiser learning rate")
    gamma: float = option(0.99, "discount factor")
    net_arch: tuple[int, ...] = option((256, 256), "hidden layer sizes, e.g. 256,256", type=parse_layers)
    objective_bonus: float = option(500.0, "training reward: bonus for reaching the objective (paper units)")
    failure_penalty: float = option(
        1000.0, "training reward: penalty when car_0 ends without reaching its objective (paper units)"
    )
    reward_scale: float = option(0.01, "training reward: scale applied to the shaped reward")
    progress_reward: bool = option(
        True,
        "train on the paper's reward R = wᵀΦ (times --reward-scale, plus the bonus) instead of the "
        "progress form",
        flag="--paper-reward",
    )
    demo_episodes: int = option(
        100, "warm start: episodes of --teacher driving car_0 per round (0: no warm start, pure RL)"
    )
    teacher: str = option("level1", "warm start: the demonstrating policy", choices=OPPONENTS)
    demo_epochs: int = option(
        30, "warm start: passes over the demonstrations (behaviour cloning for PPO, DQfD-style for DQN)"
    )
    dagger_rounds: int = option(
        3, "warm start: rounds in which the network drives and the teacher labels the states it visits"
    )
    progress_bar: bool = option(True, "no progress bar (evaluations are printed)", flag="--no-progress-bar")
    verbose: int = 1
    algo_kwargs: dict = field(default_factory=dict)

    @property
    def processes(self) -> int:
        """How many CPUs the run's envs use: the batched opponent's threads, or one worker
        process per env (the warm start's demonstration workers follow it)."""
        return self.threads if self.vec_env == "batched" else self.n_envs

    def arrivals(self) -> ArrivalConfig | None:
        """The traffic of ``--env traffic`` (the Gymnasium view's default duration, the flow and mix
        of the settings), None for ``--env encounter``; a ValueError naming a bad flow or mix."""
        if self.env != "traffic":
            return None
        try:
            return ArrivalConfig(
                flow=self.traffic_flow, duration=DEFAULT_ARRIVALS["duration"], mix=parse_mix(self.traffic_mix)
            )
        except ValueError as error:
            raise ValueError(f"--traffic-flow / --traffic-mix: {error}") from None

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {list(ALGOS)}, got {self.algo!r}")
        if self.env not in TRAIN_ENVS:
            raise ValueError(f"env must be one of {list(TRAIN_ENVS)}, got {self.env!r}")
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
        if self.env == "traffic":
            if self.vec_env == "batched":
                raise ValueError(
                    "--env traffic runs on SB3's vector envs: pass --vec-env dummy (one process) or subproc "
                    "(worker processes); the batched vector env (the default) steps encounters only"
                )
            if self.demo_episodes:
                raise ValueError(
                    "--env traffic trains by pure RL: pass --demo-episodes 0; the warm start's teachers "
                    "act on the encounter env's infos, not on the traffic view's"
                )
            try:  # the mix's drivers resolved, and no "agent" in it (the view's ego is the one agent)
                TrafficGymEnv(self.arrivals()).close()
            except ValueError as error:
                raise ValueError(f"--env traffic: {error}") from None
