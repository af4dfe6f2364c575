"""Training a baseline: ``roundabout train-rl`` and :func:`train`."""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor
from tqdm.auto import tqdm

from agents.registry import make_policy
from agents.rl.features import RoundaboutFeatures
from agents.rl.settings import EVAL_SEED_OFFSET, TrainSettings
from agents.rl.training_env import make_training_env
from agents.rl.vec_env import make_batched_training_env
from agents.rl.warm_start import DQfD, warm_start
from agents.torch_threads import set_torch_threads
from roundabout_env import RoundaboutConfig
from roundabout_env.traffic import road_config
from roundabout_env.traffic_env import OBSERVED_CARS

#: DQN takes one gradient step per this many transitions (train_freq 4 on 2 envs, as the models
#: shipped before the vector env were trained; 8 gradient steps per step of 64 copies).
REPLAY_PERIOD = 8


def algo_kwargs(settings: TrainSettings) -> dict:
    """Hyper-parameters per algorithm (defaults shown by ``roundabout train-rl --help``)."""
    policy_kwargs = {"features_extractor_class": RoundaboutFeatures, "net_arch": list(settings.net_arch)}
    common = {
        "learning_rate": settings.learning_rate,
        "gamma": settings.gamma,
        "seed": settings.seed,
        "policy_kwargs": policy_kwargs,
        "device": "cpu",
        "verbose": 0,
    }
    if settings.algo == "ppo":
        n_steps = max(64, 2048 // settings.n_envs)
        specific = {
            "n_steps": n_steps,
            "batch_size": 256,
            "n_epochs": 10,
            "gae_lambda": 0.95,
            "ent_coef": 0.01,
            "clip_range": 0.2,
        }
    else:
        specific = {
            "buffer_size": 100_000,
            "learning_starts": 2_000,
            "batch_size": 64,
            # one gradient step per REPLAY_PERIOD transitions whatever the env count (SB3 counts
            # train_freq in vec-env steps of n_envs transitions each)
            "train_freq": max(1, REPLAY_PERIOD // settings.n_envs),
            "gradient_steps": max(1, settings.n_envs // REPLAY_PERIOD),
            "target_update_interval": 2_000,
            "exploration_fraction": 0.3,
            "exploration_final_eps": 0.05,
            # after a warm start, explore around the pretrained greedy policy instead of at random
            "exploration_initial_eps": 0.3 if settings.demo_episodes else 1.0,
        }
    return {**common, **specific, **settings.algo_kwargs}


class SameEncountersEval(EvalCallback):
    """SB3's EvalCallback whose every evaluation plays the same encounters (or traffic runs).

    Before each evaluation the eval env (one Gymnasium view) is given ``first_seed`` for its next
    reset, so an evaluation of N episodes plays encounter ``first_seed`` and then the N − 1 encounters
    that the view's unseeded resets draw from it (each one ``run_episode``'s encounter of the
    reset info's ``"encounter_seed"``, by :func:`roundabout_env.encounter_seeds`; in the traffic
    view, run ``first_seed`` and then the runs its unseeded resets draw, the reset info's
    ``"run_seed"``). Success rates of different evaluations are then measured on the same test.
    """

    def __init__(self, eval_env, first_seed: int, **kwargs):
        super().__init__(eval_env, **kwargs)
        self.first_seed = first_seed

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:  # EvalCallback's own test
            self.eval_env.seed(self.first_seed)
        return super()._on_step()


class ProgressBar(BaseCallback):
    """A tqdm progress bar over environment steps (SB3's own bar needs rich).

    Args:
        total: the number of environment steps the bar counts to.
    """

    def __init__(self, total: int):
        super().__init__()
        self.total = total

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, desc="training", unit="step", smoothing=0.1)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class EvalLog(BaseCallback):
    """After each evaluation of :class:`SameEncountersEval`: a row of ``out/eval.csv``, a printed
    line with the success rate, and ``out/best_model.zip`` when the success rate is the best so far.

    Args:
        out: the run's folder.
        settings: the run's settings (``progress_bar``, ``verbose``).
        evaluations: the list the rows are appended to (one dict per evaluation).
    """

    def __init__(self, out: Path, settings: TrainSettings, evaluations: list[dict]):
        super().__init__()
        self.out, self.settings, self.evaluations = out, settings, evaluations

    def _on_step(self) -> bool:
        parent = self.parent
        successes = parent.evaluations_successes[-1] if parent.evaluations_successes else []
        row = {
            "timesteps": int(self.num_timesteps),
            "success_rate": float(np.mean(successes)) if len(successes) else float("nan"),
            "mean_training_return": float(parent.last_mean_reward),
            "mean_episode_length": float(np.mean(parent.evaluations_length[-1])),
        }
        self.logger.record("eval/success_rate", row["success_rate"])
        if not self.evaluations or row["success_rate"] > max(e["success_rate"] for e in self.evaluations):
            self.model.save(self.out / "best_model.zip")
        self.evaluations.append(row)
        with open(self.out / "eval.csv", "w") as handle:
            handle.write(",".join(row) + "\n")
            handle.writelines(eval_csv_line(entry) + "\n" for entry in self.evaluations)
        message = (
            f"eval @ {row['timesteps']} steps: success rate {row['success_rate']:.0%} over "
            f"{len(successes)} episodes, mean training return {row['mean_training_return']:.2f}, "
            f"mean length {row['mean_episode_length']:.0f}"
        )
        if self.settings.progress_bar:
            tqdm.write(message)
        elif self.settings.verbose:
            print(message)
        return True


def eval_csv_line(row: dict) -> str:
    """One row of ``eval.csv``: the step count in full, the rates and means to 6 digits."""
    return ",".join(str(value) if isinstance(value, int) else f"{value:.6g}" for value in row.values())


def training_reward_settings(settings: TrainSettings) -> dict:
    """The :class:`~agents.rl.training_env.TrainingReward` arguments of a run."""
    return {
        "objective_bonus": settings.objective_bonus,
        "failure_penalty": settings.failure_penalty,
        "scale": settings.reward_scale,
        "progress": settings.progress_reward,
    }


def _make_envs(settings: TrainSettings, reward: dict):
    """The training VecEnv (``n_envs`` copies: the batched vector env by default, else SB3's
    ``SubprocVecEnv`` worker processes or ``DummyVecEnv``, per ``settings.vec_env``; the traffic
    view only the latter two) and the one-copy evaluation VecEnv."""
    arrivals = settings.arrivals()
    env_kwargs = (
        {"opponent": settings.opponent, **reward} if arrivals is None else {"arrivals": arrivals, **reward}
    )
    if settings.vec_env == "batched":
        env = VecMonitor(
            make_batched_training_env(settings.n_envs, settings.opponent, settings.threads, reward)
        )
        env.seed(settings.seed)
    else:
        env = make_vec_env(
            make_training_env,
            n_envs=settings.n_envs,
            seed=settings.seed,
            vec_env_cls=SubprocVecEnv if settings.vec_env == "subproc" else DummyVecEnv,
            env_kwargs=env_kwargs,
        )
    eval_env = make_vec_env(make_training_env, n_envs=1, vec_env_cls=DummyVecEnv, env_kwargs=env_kwargs)
    return env, eval_env


def _new_model(settings: TrainSettings, env, reward: dict, command: str | None):
    """A fresh PPO or DQfD model on ``env``, carrying the run's settings in ``model.roundabout``
    (saved inside every zip of the run, read back by SB3Policy)."""
    algo_class = {"ppo": stable_baselines3.PPO, "dqn": DQfD}[settings.algo]
    model = algo_class("MlpPolicy", env, **algo_kwargs(settings))
    model.roundabout = {
        "algo": settings.algo,
        **trained_env(settings),
        "timesteps": settings.timesteps,
        "seed": settings.seed,
        "training_reward": reward,
        "command": command,
        "versions": _versions(),
    }
    return model


def trained_env(settings: TrainSettings) -> dict:
    """What a model was trained in, for ``model.roundabout``: ``env`` ("encounter" or "traffic"),
    the encounter's ``opponent`` or the traffic's ``arrivals`` (the ArrivalConfig as a dict) and
    ``observed`` cars, and ``config_hash``, the hash of the env's RoundaboutConfig (the default
    road; in traffic with n_cars = the capacity and max_steps = the run's steps)."""
    arrivals = settings.arrivals()
    if arrivals is None:
        encounter = RoundaboutConfig()  # training encounters use the default config
        return {"env": "encounter", "opponent": settings.opponent, "config_hash": encounter.config_hash()}
    return {
        "env": "traffic",
        "opponent": None,
        "arrivals": json.loads(json.dumps(arrivals.to_dict())),
        "observed": OBSERVED_CARS,
        "config_hash": road_config(None, arrivals).config_hash(),
    }


def _callbacks(settings: TrainSettings, eval_env, out: Path, evaluations: list[dict]) -> CallbackList:
    """Progress bar, checkpoints and the same-encounters evaluation, as the settings ask."""
    callbacks = []
    if settings.progress_bar:
        callbacks.append(ProgressBar(settings.timesteps))
    if settings.checkpoint_freq:
        callbacks.append(
            CheckpointCallback(
                max(1, settings.checkpoint_freq // settings.n_envs),
                str(out / "checkpoints"),
                name_prefix=settings.algo,
            )
        )
    if settings.eval_freq:
        callbacks.append(
            SameEncountersEval(
                eval_env,
                settings.seed + EVAL_SEED_OFFSET,
                callback_after_eval=EvalLog(out, settings, evaluations),
                n_eval_episodes=settings.eval_episodes,
                eval_freq=max(1, settings.eval_freq // settings.n_envs),
                deterministic=True,
                log_path=str(out / "eval"),
                verbose=0,
            )
        )
    return CallbackList(callbacks)


def train(settings: TrainSettings, out: str | Path, command: str | None = None) -> dict:
    """Train an SB3 agent as car_0 of an encounter (or the ego of the traffic view, ``settings.env``)
    and save it to ``out/model.zip``.

    Writes, under ``out``: ``model.zip`` (the final model, with the run's settings in its
    ``roundabout`` attribute), ``best_model.zip`` (best evaluation success rate),
    ``checkpoints/``, ``eval/evaluations.npz`` (SB3's), ``eval.csv`` (timesteps, success rate,
    mean training return, mean episode length) and ``train.json`` (settings, timing, the last
    evaluation). Returns the summary of ``train.json``.
    """
    settings.validate()
    if settings.env == "encounter":  # an unknown opponent or teacher fails before any worker starts
        make_policy(settings.opponent)
    if settings.demo_episodes:
        make_policy(settings.teacher)
    set_torch_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reward = training_reward_settings(settings)
    env, eval_env = _make_envs(settings, reward)
    model = _new_model(settings, env, reward, command)
    warm = None
    if settings.demo_episodes:
        warm_clock = time.perf_counter()
        warm = warm_start(model, settings, reward, out)
        warm["seconds"] = round(time.perf_counter() - warm_clock, 2)
        if settings.verbose:
            print(f"warm start: {json.dumps(warm)}")
        model.roundabout["warm_start"] = warm
    evaluations: list[dict] = []
    start = time.perf_counter()
    try:
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        model.learn(
            total_timesteps=settings.timesteps, callback=_callbacks(settings, eval_env, out, evaluations)
        )
    finally:
        elapsed = time.perf_counter() - start
        env.close()
        eval_env.close()
    summary = {
        "settings": {**asdict(settings), "net_arch": list(settings.net_arch)},
        "command": command,
        "timesteps_done": int(model.num_timesteps),
        "train_seconds": round(elapsed, 2),
        "steps_per_second": round(model.num_timesteps / elapsed, 1),
        "warm_start": warm,
        "last_eval": evaluations[-1] if evaluations else None,
        "evaluations": evaluations,
        "versions": _versions(),
    }
    model.roundabout["timesteps"] = int(model.num_timesteps)
    model.save(out / "model.zip")
    (out / "train.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _versions() -> dict:
    import roundabout_env

    return {
        "roundabout_env": roundabout_env.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
    }
