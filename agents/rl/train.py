"""RL baselines with stable-baselines3: training on the Gymnasium view, and saved models as policies.

Training (``roundabout train-rl``, :func:`train`) drives car_0 of ``roundabout_env/Roundabout-v0``
against an opponent policy (default "mixed", the paper's random-type level-k driver), through
SB3's ``make_vec_env`` (a ``SubprocVecEnv`` of worker processes when ``n_envs > 1``), with torch
held to one thread per process, a progress bar, checkpoints, and an evaluation callback that logs
the success rate (the paper's definition: ``info["outcome"] == "success"``) on the same encounters
at every evaluation (:class:`SameEncountersEval`).

Two things are added for training only, and both travel with the saved model:

* **Input layer.** The network's first layer is :class:`RoundaboutFeatures` (no trainable
  weights): each of the 25 observation values divided by the bound of the env's Box (±46 m
  positions become ±1), and 9 values computed from them in the car's own frame (where the route
  reference point, the island centre and the other car are, ahead and to the left). It is part
  of the saved network, so a saved model takes the env's raw observations.
* **Training reward** (:class:`TrainingReward`, a wrapper; the env is unchanged). The paper's
  stage reward R = wᵀΦ carries the level of the distance still to go, 5·φ3, worth −300 to −500
  per step at the start of an encounter, so the return of a clean 60-step drive (about −10 000)
  is far below that of leaving the road at once (−500 and the episode ends): an agent trained on
  R learns to drive off the road. The training reward replaces the level of φ3 by its change:

      r = (R − w3·φ3 + w3·(φ3 − φ3_prev) + bonus·1{objective} − failure·1{ended otherwise}) · scale
        = (R − w3·φ3_prev + bonus·1{objective} − failure·1{ended otherwise}) · scale

  i.e. 5 points per metre of progress along the route, the paper's collision (−1000), off-road
  (−500), safety (−100) and marking (−50) penalties and speed term as they are, a bonus for
  reaching the objective (default 500) and a penalty for car_0's episode ending any other way:
  collision, off road, deadlock or timeout (default 1000). Without that penalty, agents find two
  cheap ways out early in training: leaving the road to escape the marking penalty, or braking
  to a stop and waiting for the deadlock. All of it times ``scale`` (default 0.01).
  At the first step of an episode φ3_prev is taken as φ3 (no progress term). SB3's ``Monitor`` wraps this
  wrapper, so ``rollout/ep_rew_mean`` and the evaluations are returns of the training reward.

**Warm start** (optional, ``--demo-episodes N``): trained from scratch for a few minutes, PPO and
DQN find the cheap ways out (braking to a stop, leaving the road) and reach no objective: on this
tight road even a hand-written pursuit controller leaves the road in most encounters. With a warm
start, the network first imitates a teacher (default level-1) on N of its episodes, then for
``--dagger-rounds`` rounds drives itself while the teacher labels the states it visits (DAgger),
and is trained on all labels so far (PPO: cross-entropy for the actor, the discounted training
returns for the critic; DQN: one-step TD plus a DQfD large-margin loss, and the transitions then
seed the replay buffer). RL then trains on the training reward as above.

A saved model becomes a policy with ``agents.make_policy("sb3", path=FILE)``; ``"ppo"`` and
``"dqn"`` are the shipped models (``agents/models/ppo_mixed.zip``, ``dqn_mixed.zip``), trained by
the commands in the README.
"""

from __future__ import annotations

import base64
import io
import json
import math
import pickle
import time
import warnings
import zipfile
from dataclasses import asdict, dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import gymnasium as gym
import numpy as np

from roundabout_env import ENV_ID, RoundaboutConfig, encounter_seeds
from roundabout_env.features import FEATURE_NAMES
from roundabout_env.observations import OBS_SIZE

from .checksums import check_model_file, sha256_file
from .policy import check_config, check_info, check_observation, check_reset
from .torch_threads import import_torch, set_torch_threads

try:
    torch = import_torch()  # held to one thread
    import stable_baselines3
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError as _error:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        f"RL baselines need stable-baselines3 and torch: pip install 'roundabout-env[rl]' ({_error})"
    ) from _error

ALGOS = ("ppo", "dqn")
OPPONENTS = ("mixed", "level0", "level1", "level2", "adaptive", "random")
SHIPPED_MODELS = {"ppo": "ppo_mixed.zip", "dqn": "dqn_mixed.zip"}
_DISTANCE = FEATURE_NAMES.index("distance")
#: Evaluations start from encounter ``settings.seed + EVAL_SEED_OFFSET``, apart from the training ones.
EVAL_SEED_OFFSET = 1_000_003


# -- training-time wrapper and network input --------------------------------------------------
class TrainingReward(gym.Wrapper):
    """The training reward of the module docstring, plus ``info["is_success"]`` at the end of an
    episode (SB3's ``EvalCallback`` logs its mean as ``eval/success_rate``).

    Args:
        env: the Gymnasium view (or a wrapper of it).
        objective_bonus: added when car_0 reaches its objective (paper units, before scaling).
        failure_penalty: subtracted when car_0's episode ends without reaching its objective
            (collision, off road, deadlock, timeout).
        scale: the factor applied to the shaped reward.
        progress: replace the level of φ3 by its change (True), or keep the paper's reward.
    """

    def __init__(
        self,
        env: gym.Env,
        objective_bonus: float = 500.0,
        failure_penalty: float = 1000.0,
        scale: float = 0.01,
        progress: bool = True,
    ):
        super().__init__(env)
        for label, value in (
            ("objective_bonus", objective_bonus),
            ("failure_penalty", failure_penalty),
            ("scale", scale),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TrainingReward: {label} must be a finite number, got {value!r}")
        if scale <= 0:
            raise ValueError(f"TrainingReward: scale must be > 0, got {scale!r}")
        self.objective_bonus = float(objective_bonus)
        self.failure_penalty = float(failure_penalty)
        self.scale = float(scale)
        self.progress = bool(progress)
        self._w3 = float(self.env.unwrapped.config.weights[_DISTANCE])
        self._previous_distance: float | None = None

    def reset(self, **kwargs):
        self._previous_distance = None
        return self.env.reset(**kwargs)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        shaped = float(reward)
        if self.progress:
            phi3 = float(info["features"][_DISTANCE])
            previous = phi3 if self._previous_distance is None else self._previous_distance
            shaped -= self._w3 * previous
            self._previous_distance = phi3
        result = info.get("result")
        if result == "objective":
            shaped += self.objective_bonus
        elif result is not None:
            shaped -= self.failure_penalty
        if terminated or truncated:
            info["is_success"] = info.get("outcome") == "success"
        return observation, shaped * self.scale, terminated, truncated, info


class RoundaboutFeatures(BaseFeaturesExtractor):
    """The network's input layer (no trainable weights): the 25 observation values divided by
    their Box bounds (so each is in [-1, 1]), followed by 9 values computed from them in the
    car's own frame, which a small MLP would otherwise have to learn to compute:

    ======  =================================================================================
    25, 26  own route reference point, ahead and left of the car: tanh(d / 5 m)
    27, 28  the roundabout centre, ahead and left of the car, / bound
    29      distance of the car from the centre, / bound
    30, 31  other car's heading relative to own, cos and sin (0 when it has left)
    32, 33  other car's position ahead and left of the car: tanh(d / 10 m) (0 when it has left)
    ======  =================================================================================

    The scale is a buffer of the network, saved and loaded with it: a saved model takes the env's
    raw observations. Saved models (the shipped ones too) refer to this class as
    ``agents.rl.RoundaboutFeatures``: renaming or moving it breaks them.
    """

    EXTRA = 9

    def __init__(self, observation_space: gym.spaces.Box):
        if observation_space.shape != (OBS_SIZE,):
            raise ValueError(
                f"RoundaboutFeatures needs the roundabout's Box({OBS_SIZE}) observations, got {observation_space}"
            )
        super().__init__(observation_space, features_dim=OBS_SIZE + self.EXTRA)
        bound = np.maximum(np.abs(observation_space.low), np.abs(observation_space.high)).astype(np.float32)
        bound[bound == 0] = 1.0
        self.register_buffer("scale", torch.as_tensor(1.0 / bound))
        self.position_bound = float(bound[0])

    def forward(self, obs):
        x, y, c, s = obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3]
        present = obs[:, 10]

        def own_frame(dx, dy):
            return dx * c + dy * s, -dx * s + dy * c

        ref_ahead, ref_left = own_frame(obs[:, 13] - x, obs[:, 14] - y)
        centre_ahead, centre_left = own_frame(-x, -y)
        oc, os_ = obs[:, 7], obs[:, 8]
        extra = torch.stack(
            [
                torch.tanh(ref_ahead / 5.0),
                torch.tanh(ref_left / 5.0),
                centre_ahead / self.position_bound,
                centre_left / self.position_bound,
                torch.sqrt(x * x + y * y) / self.position_bound,
                (oc * c + os_ * s) * present,
                (os_ * c - oc * s) * present,
                torch.tanh(obs[:, 11] / 10.0) * present,
                torch.tanh(obs[:, 12] / 10.0) * present,
            ],
            dim=1,
        )
        return torch.cat([obs * self.scale, extra], dim=1)


def make_env(
    opponent="mixed", config: RoundaboutConfig | dict | None = None, threads: int | None = 1
) -> gym.Env:
    """The Gymnasium view (car_0 vs ``opponent``); also sets torch to ``threads`` threads in the
    process that makes it (a ``SubprocVecEnv`` worker). Module-level, so it pickles."""
    import roundabout_env  # noqa: F401  (registers ENV_ID in this process)

    if threads is not None:
        set_torch_threads(threads)
    return gym.make(ENV_ID, opponent=opponent, config=config)


def make_training_env(
    opponent="mixed",
    config: RoundaboutConfig | dict | None = None,
    objective_bonus: float = 500.0,
    failure_penalty: float = 1000.0,
    scale: float = 0.01,
    progress: bool = True,
) -> gym.Env:
    """:func:`make_env` inside :class:`TrainingReward`: what ``train`` hands to ``make_vec_env``."""
    return TrainingReward(
        make_env(opponent, config),
        objective_bonus=objective_bonus,
        failure_penalty=failure_penalty,
        scale=scale,
        progress=progress,
    )


# -- training ---------------------------------------------------------------------------------
@dataclass
class TrainSettings:
    """Every knob of a training run (each is a flag of ``roundabout train-rl``)."""

    algo: str = "ppo"
    timesteps: int = 100_000
    opponent: str = "mixed"
    seed: int = 0
    n_envs: int = 2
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

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {list(ALGOS)}, got {self.algo!r}")
        for name in ("timesteps", "n_envs", "eval_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("eval_freq", "checkpoint_freq", "demo_episodes", "demo_epochs", "dagger_rounds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0 (0: off), got {value!r}")
        if not all(isinstance(n, int) and n > 0 for n in self.net_arch) or not self.net_arch:
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")


def _algo_kwargs(settings: TrainSettings) -> dict:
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
            "train_freq": 4,
            "gradient_steps": 1,
            "target_update_interval": 2_000,
            "exploration_fraction": 0.3,
            "exploration_final_eps": 0.05,
            # after a warm start, explore around the pretrained greedy policy instead of at random
            "exploration_initial_eps": 0.3 if settings.demo_episodes else 1.0,
        }
    return {**common, **specific, **settings.algo_kwargs}


class SameEncountersEval(EvalCallback):
    """SB3's EvalCallback whose every evaluation plays the same encounters.

    Before each evaluation the eval env (one Gymnasium view) is given ``first_seed`` for its next
    reset, so an evaluation of N episodes plays encounter ``first_seed`` and then the N − 1 encounters
    that the view's unseeded resets draw from it (each one ``run_episode``'s encounter of the
    reset info's ``"encounter_seed"``, by :func:`roundabout_env.encounter_seeds`). Success rates
    of different evaluations are then measured on the same test.
    """

    def __init__(self, eval_env, first_seed: int, **kwargs):
        super().__init__(eval_env, **kwargs)
        self.first_seed = first_seed

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:  # EvalCallback's own test
            self.eval_env.seed(self.first_seed)
        return super()._on_step()


def _progress_callback(total: int):
    """A tqdm progress bar over environment steps (SB3's own bar needs rich)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class ProgressBar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, desc="training", unit="step", smoothing=0.1)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return ProgressBar()


# -- warm start from demonstrations -----------------------------------------------------------
@dataclass(frozen=True)
class _DemoJob:
    teacher: str
    opponent: str
    seeds: tuple[int, ...]
    reward: tuple[tuple[str, object], ...]
    student: str | None = None


def _demo_job(job: _DemoJob) -> tuple[list[tuple], list[str]]:
    """Episodes in the training env, car_0 driven by the teacher, or by the student (a saved
    model) with the teacher's action recorded as the label (DAgger). Returns per step (obs,
    applied action, teacher's action, reward, next_obs, terminated, truncated), and the
    episodes' outcomes (module level, for worker processes)."""
    from .registry import make_policy

    env = make_training_env(job.opponent, **dict(job.reward))
    teacher = make_policy(job.teacher)
    student = SB3Policy(job.student) if job.student else None
    steps, outcomes = [], []
    for seed in job.seeds:
        observation, info = env.reset(seed=seed)
        car_0_seed = encounter_seeds(seed).policies[0]  # as run_episode seeds car_0 (roundabout_env.seeds)
        teacher.reset("car_0", env.unwrapped.config, seed=car_0_seed)
        if student is not None:
            student.reset("car_0", env.unwrapped.config, seed=car_0_seed)
        while True:
            label = int(teacher.act(observation, info))
            action = label if student is None else student.act(observation, info)
            next_observation, reward, terminated, truncated, info = env.step(action)
            steps.append(
                (
                    observation,
                    action,
                    label,
                    float(reward),
                    next_observation,
                    bool(terminated),
                    bool(truncated),
                )
            )
            observation = next_observation
            if terminated or truncated:
                outcomes.append(info["outcome"])
                break
    env.close()
    return steps, outcomes


def collect_demonstrations(
    settings: TrainSettings, reward: dict, student: str | None = None, round_index: int = 0
) -> dict:
    """``settings.demo_episodes`` episodes against the training opponent, with the training
    reward, on seeds apart from the training and evaluation ones (and from other rounds): the
    teacher drives, or with ``student`` (a saved model) the student drives and the teacher
    labels. Returns arrays obs, actions (applied), labels (teacher's), rewards, next_obs,
    terminated, truncated, returns (discounted with ``settings.gamma``), and ``success_rate``."""
    from .parallel import imap_ordered

    first = settings.seed + 2_000_003 + round_index * settings.demo_episodes
    seeds = list(range(first, first + settings.demo_episodes))
    jobs = [
        _DemoJob(
            settings.teacher,
            settings.opponent,
            tuple(seeds[i : i + 5]),
            tuple(sorted(reward.items())),
            student,
        )
        for i in range(0, len(seeds), 5)
    ]
    label = "demonstrations" if student is None else f"DAgger round {round_index}"
    steps, outcomes = [], []
    for chunk_steps, chunk_outcomes in imap_ordered(
        _demo_job,
        jobs,
        workers=min(settings.n_envs, len(jobs)),
        description=label if settings.progress_bar else None,
    ):
        steps.extend(chunk_steps)
        outcomes.extend(chunk_outcomes)
    obs, actions, labels, rewards, next_obs, terminated, truncated = (
        np.array(column) for column in zip(*steps)
    )
    returns = np.zeros(len(rewards))
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        if terminated[i] or truncated[i]:
            running = 0.0
        running = rewards[i] + settings.gamma * running
        returns[i] = running
    return {
        "obs": obs.astype(np.float32),
        "actions": actions.astype(np.int64),
        "labels": labels.astype(np.int64),
        "rewards": rewards.astype(np.float32),
        "next_obs": next_obs.astype(np.float32),
        "terminated": terminated,
        "truncated": truncated,
        "returns": returns.astype(np.float32),
        "success_rate": float(np.mean([o == "success" for o in outcomes])),
    }


def _concat(first: dict, second: dict) -> dict:
    return {key: np.concatenate([first[key], second[key]]) for key in first if key != "success_rate"}


def warm_start(model, settings: TrainSettings, reward: dict, out: Path) -> dict:
    """Demonstrations of the teacher, then ``settings.dagger_rounds`` DAgger rounds: the
    pretrained network drives, the teacher labels the states it visits, and the network is
    trained again on everything so far (PPO: behaviour cloning of the actor and regression of the
    critic on the returns; DQN: TD plus large-margin loss, and at the end every transition goes
    into the replay buffer). Returns a summary (per round: data size, the driving network's
    success rate, the fit)."""
    data = collect_demonstrations(settings, reward)
    summary = {
        "teacher": settings.teacher,
        "episodes_per_round": settings.demo_episodes,
        "teacher_success_rate": data["success_rate"],
        "rounds": [],
    }
    pretrain = pretrain_ppo if settings.algo == "ppo" else pretrain_dqn
    summary["rounds"].append(
        {"transitions": len(data["actions"]), **pretrain(model, data, settings.demo_epochs, settings.seed)}
    )
    student = out / "warm_start.zip"
    for round_index in range(1, settings.dagger_rounds + 1):
        model.save(student)
        _MODEL_CACHE.clear()
        new = collect_demonstrations(settings, reward, student=str(student), round_index=round_index)
        data = _concat(data, new)
        fit = pretrain(model, data, settings.demo_epochs, settings.seed + round_index)
        summary["rounds"].append(
            {"transitions": len(data["actions"]), "driving_success_rate": new["success_rate"], **fit}
        )
        if settings.verbose:
            print(
                f"DAgger round {round_index}: the network drove to {new['success_rate']:.0%} success; "
                f"{len(data['actions'])} labelled states, fit accuracy {fit['accuracy']:.1%}"
            )
    model.save(student)
    if settings.algo == "dqn":
        summary["replay_buffer_transitions"] = fill_replay_buffer(model, data)
        model.set_demonstrations(data["obs"], data["labels"])
    return summary


def _minibatches(count: int, size: int, rng: np.random.Generator):
    order = rng.permutation(count)
    for start in range(0, count, size):
        yield torch.as_tensor(order[start : start + size])


def pretrain_ppo(model, demos: dict, epochs: int, seed: int) -> dict:
    """Behaviour cloning of the actor (cross-entropy on the teacher's actions) and regression of
    the critic on the demonstrations' discounted returns. Returns the final accuracy and losses."""
    policy = model.policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    obs, actions, returns = (torch.as_tensor(demos[key]) for key in ("obs", "labels", "returns"))
    rng = np.random.default_rng(seed)
    policy.set_training_mode(True)
    for _ in range(epochs):
        for index in _minibatches(len(actions), 256, rng):
            values, log_prob, _ = policy.evaluate_actions(obs[index], actions[index])
            loss = -log_prob.mean() + 0.5 * torch.nn.functional.mse_loss(values.flatten(), returns[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    policy.set_training_mode(False)
    with torch.no_grad():
        predicted = policy.get_distribution(obs).distribution.probs.argmax(dim=1)
        values = policy.predict_values(obs).flatten()
    return {
        "accuracy": float((predicted == actions).float().mean()),
        "value_mse": float(((values - returns) ** 2).mean()),
    }


class DQfD(stable_baselines3.DQN):
    """SB3's DQN with the large-margin loss of DQfD (Hester et al., 2018) kept on during RL: each
    gradient step adds ``margin_weight`` × the margin loss on a batch of teacher-labelled states,
    so that TD updates on exploration data do not undo the warm start. Without demonstrations
    (``set_demonstrations`` not called) it is plain DQN. Saved models load with ``DQN.load``."""

    margin = 0.8
    margin_weight = 1.0
    _demo_obs = None
    _demo_labels = None

    def set_demonstrations(
        self, obs: np.ndarray, labels: np.ndarray, margin: float = 0.8, margin_weight: float = 1.0
    ) -> None:
        self._demo_obs = torch.as_tensor(obs, dtype=torch.float32)
        self._demo_labels = torch.as_tensor(labels, dtype=torch.int64)
        self.margin, self.margin_weight = float(margin), float(margin_weight)
        self._demo_rng = np.random.default_rng(self.seed)

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_demo_obs", "_demo_labels", "_demo_rng"]

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses, margins = [], []
        for _ in range(gradient_steps):
            replay = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = replay.discounts if replay.discounts is not None else self.gamma
            with torch.no_grad():
                next_q = self.q_net_target(replay.next_observations).max(dim=1).values.reshape(-1, 1)
                target_q = replay.rewards + (1 - replay.dones) * discounts * next_q
            current_q = torch.gather(self.q_net(replay.observations), dim=1, index=replay.actions.long())
            loss = torch.nn.functional.smooth_l1_loss(current_q, target_q)
            if self._demo_obs is not None:
                index = torch.as_tensor(self._demo_rng.integers(len(self._demo_labels), size=batch_size))
                margin = margin_loss(self.q_net(self._demo_obs[index]), self._demo_labels[index], self.margin)
                margins.append(margin.item())
                loss = loss + self.margin_weight * margin
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        if margins:
            self.logger.record("train/margin_loss", np.mean(margins))


def margin_loss(q: torch.Tensor, labels: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss: mean of max_a [Q(s, a) + margin·1{a ≠ label}] − Q(s, label)."""
    margins = torch.full_like(q, margin)
    margins.scatter_(1, labels[:, None], 0.0)
    return ((q + margins).max(dim=1).values - q.gather(1, labels[:, None]).flatten()).mean()


def fill_replay_buffer(model, demos: dict) -> int:
    """Put the demonstration transitions (applied actions) into a DQN's replay buffer; returns
    how many (a multiple of the env count)."""
    buffer = model.replay_buffer
    n_envs = buffer.n_envs
    count = len(demos["actions"]) // n_envs * n_envs
    for start in range(0, count, n_envs):
        part = slice(start, start + n_envs)
        infos = [{"TimeLimit.truncated": bool(t)} for t in demos["truncated"][part]]
        buffer.add(
            demos["obs"][part],
            demos["next_obs"][part],
            demos["actions"][part].reshape(n_envs, 1),
            demos["rewards"][part],
            demos["terminated"][part] | demos["truncated"][part],
            infos,
        )
    return count


def pretrain_dqn(
    model, demos: dict, epochs: int, seed: int, margin: float = 0.8, margin_weight: float = 1.0
) -> dict:
    """DQfD-style pretraining of the Q-network on the demonstrations: the one-step TD loss on the
    applied actions plus a large-margin loss that puts the teacher's action at least ``margin``
    above the others. Returns the final accuracy (greedy action = teacher's)."""
    q_net, target = model.q_net, model.q_net_target
    optimizer = torch.optim.Adam(q_net.parameters(), lr=5e-4)
    obs, actions, labels, rewards, next_obs = (
        torch.as_tensor(demos[key]) for key in ("obs", "actions", "labels", "rewards", "next_obs")
    )
    not_done = torch.as_tensor(~demos["terminated"]).float()
    rng = np.random.default_rng(seed)
    q_net.set_training_mode(True)
    for _ in range(epochs):
        for index in _minibatches(len(actions), 64, rng):
            q = q_net(obs[index])
            q_taken = q.gather(1, actions[index, None]).flatten()
            with torch.no_grad():
                bootstrap = target(next_obs[index]).max(dim=1).values
                td_target = rewards[index] + model.gamma * not_done[index] * bootstrap
            loss = torch.nn.functional.smooth_l1_loss(q_taken, td_target) + margin_weight * margin_loss(
                q, labels[index], margin
            )
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        target.load_state_dict(q_net.state_dict())
    q_net.set_training_mode(False)
    with torch.no_grad():
        accuracy = float((q_net(obs).argmax(dim=1) == labels).float().mean())
    return {"accuracy": accuracy}


def train(settings: TrainSettings, out: str | Path, command: str | None = None) -> dict:
    """Train an SB3 agent as car_0 and save it to ``out/model.zip``.

    Writes, under ``out``: ``model.zip`` (the final model, with the run's settings in its
    ``roundabout`` attribute), ``best_model.zip`` (best evaluation success rate),
    ``checkpoints/``, ``eval/evaluations.npz`` (SB3's), ``eval.csv`` (timesteps, success rate,
    mean training return, mean episode length) and ``train.json`` (settings, timing, the last evaluation). Returns the summary of
    ``train.json``.
    """
    settings.validate()
    from .registry import make_policy

    make_policy(settings.opponent)  # an unknown opponent or teacher fails before any worker starts
    if settings.demo_episodes:
        make_policy(settings.teacher)
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
    )
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    set_torch_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reward = {
        "objective_bonus": settings.objective_bonus,
        "failure_penalty": settings.failure_penalty,
        "scale": settings.reward_scale,
        "progress": settings.progress_reward,
    }
    env_kwargs = {"opponent": settings.opponent, **reward}
    vec_cls = SubprocVecEnv if settings.n_envs > 1 else DummyVecEnv
    env = make_vec_env(
        make_training_env,
        n_envs=settings.n_envs,
        seed=settings.seed,
        vec_env_cls=vec_cls,
        env_kwargs=env_kwargs,
    )
    eval_env = make_vec_env(make_training_env, n_envs=1, vec_env_cls=DummyVecEnv, env_kwargs=env_kwargs)
    algo_class = {"ppo": stable_baselines3.PPO, "dqn": DQfD}[settings.algo]
    model = algo_class("MlpPolicy", env, **_algo_kwargs(settings))
    model.roundabout = {  # saved inside every zip of the run, read back by SB3Policy
        "algo": settings.algo,
        "opponent": settings.opponent,
        "timesteps": settings.timesteps,
        "seed": settings.seed,
        "training_reward": reward,
        "command": command,
        "versions": _versions(),
        "config_hash": RoundaboutConfig().config_hash(),  # training envs use the default config
    }

    warm = None
    if settings.demo_episodes:
        warm_clock = time.perf_counter()
        warm = warm_start(model, settings, reward, out)
        warm["seconds"] = round(time.perf_counter() - warm_clock, 2)
        if settings.verbose:
            print(f"warm start: {json.dumps(warm)}")
        model.roundabout["warm_start"] = warm

    evaluations: list[dict] = []

    class EvalLog(BaseCallback):
        """After each evaluation: a row of eval.csv, a printed line with the success rate, and
        best_model.zip when the success rate is the best so far."""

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
            if not evaluations or row["success_rate"] > max(e["success_rate"] for e in evaluations):
                self.model.save(out / "best_model.zip")
            evaluations.append(row)
            with open(out / "eval.csv", "w") as handle:
                handle.write(",".join(row) + "\n")
                handle.writelines(
                    ",".join(f"{v:.6g}" for v in entry.values()) + "\n" for entry in evaluations
                )
            message = (
                f"eval @ {row['timesteps']} steps: success rate {row['success_rate']:.0%} over {len(successes)} "
                f"episodes, mean training return {row['mean_training_return']:.2f}, mean length {row['mean_episode_length']:.0f}"
            )
            if settings.progress_bar:
                from tqdm.auto import tqdm

                tqdm.write(message)
            elif settings.verbose:
                print(message)
            return True

    callbacks = []
    if settings.progress_bar:
        callbacks.append(_progress_callback(settings.timesteps))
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
                callback_after_eval=EvalLog(),
                n_eval_episodes=settings.eval_episodes,
                eval_freq=max(1, settings.eval_freq // settings.n_envs),
                deterministic=True,
                log_path=str(out / "eval"),
                verbose=0,
            )
        )
    start = time.perf_counter()
    try:
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        model.learn(total_timesteps=settings.timesteps, callback=CallbackList(callbacks))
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


# -- saved models as policies -----------------------------------------------------------------
# An SB3 zip keeps the non-JSON parts of its "data" entry (spaces, policy class and kwargs,
# schedules, ...) as cloudpickle bytes, and SB3.load unpickles them: unpickling runs whatever the
# file asks for. By default they are unpickled here instead, by an unpickler that only builds the
# objects below, and handed to SB3 as ``custom_objects``, so SB3 unpickles nothing itself; the
# weights (policy.pth, ...) SB3 reads with torch.load(weights_only=True).
#: Modules whose classes (and only classes) a saved model's objects may be built from.
_SAFE_CLASS_MODULES = (
    "gymnasium.spaces",
    "stable_baselines3.common.policies",
    "stable_baselines3.ppo.policies",
    "stable_baselines3.dqn.policies",
    "stable_baselines3.common.torch_layers",
    "stable_baselines3.common.utils",
    "stable_baselines3.common.type_aliases",
    "stable_baselines3.common.buffers",
    "torch.nn.modules.activation",
    "torch.optim",
    "numpy.random",
    "collections",
    "agents.rl",
)
#: Functions numpy's and numpy.random's pickles call to rebuild arrays, scalars and generators.
_SAFE_FUNCTIONS = (
    {
        (f"numpy.{core}.{module}", name)
        for core in ("core", "_core")
        for module, name in (
            ("numeric", "_frombuffer"),
            ("multiarray", "_reconstruct"),
            ("multiarray", "scalar"),
        )
    }
    | {
        ("numpy.random._pickle", name)
        for name in ("__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor")
    }
    | {
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
    }
)


def _in_safe_module(module: str) -> bool:
    return any(module == safe or module.startswith(safe + ".") for safe in _SAFE_CLASS_MODULES)


class _ModelObjectUnpickler(pickle.Unpickler):
    """Builds only the classes defined in :data:`_SAFE_CLASS_MODULES` and the :data:`_SAFE_FUNCTIONS`."""

    def find_class(self, module: str, name: str):
        if (module, name) in _SAFE_FUNCTIONS:
            return super().find_class(module, name)
        if "." not in name and _in_safe_module(module):
            found = super().find_class(module, name)
            if isinstance(found, type) and _in_safe_module(
                found.__module__
            ):  # not a class merely imported there
                return found
        raise pickle.UnpicklingError(f"{module}.{name}")


def _read_data(path: Path) -> dict:
    """The JSON ``data`` entry of an SB3 zip, or a ValueError naming the file."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(
            f"{path} is not a stable-baselines3 model file (a zip with a 'data' entry): {error}"
        ) from None
    if not isinstance(data, dict):
        raise ValueError(
            f"{path} is not a stable-baselines3 model file: its 'data' entry is not a JSON object"
        )
    return data


def safe_objects(path: Path, data: dict) -> dict:
    """The pickled entries of an SB3 zip's ``data``, unpickled by :class:`_ModelObjectUnpickler`
    (for ``custom_objects``); a ValueError naming the file, the entry and what it asked to call
    when an entry needs anything else."""
    objects = {}
    for key, value in data.items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        try:
            objects[key] = _ModelObjectUnpickler(io.BytesIO(base64.b64decode(value[":serialized:"]))).load()
        except pickle.UnpicklingError as error:
            raise ValueError(
                f"{path}: the entry {key!r} of its 'data' asks to call {error}, which loading a model never needs, so the "
                "file was refused (it may be malicious). Only load models you trust; if you trust this one, pass "
                "allow_pickle=True to let stable-baselines3 unpickle it"
            ) from None
        except Exception as error:  # noqa: BLE001 - truncated or garbled pickle bytes
            raise ValueError(
                f"{path}: the entry {key!r} of its 'data' is damaged ({type(error).__name__}: {error})"
            ) from None
    return objects


def detect_algo(path: Path) -> str:
    """ "ppo" or "dqn" from a saved SB3 zip's policy class; a ValueError if it is neither."""
    data = _read_data(path)
    meta = data.get("roundabout")
    if isinstance(meta, dict) and meta.get("algo") in ALGOS:
        return meta["algo"]
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if module.startswith("stable_baselines3.dqn"):
        return "dqn"
    if module.startswith("stable_baselines3.common.policies"):
        return "ppo"
    raise ValueError(
        f"{path}: cannot tell the algorithm from the policy class {module or policy!r}; pass algo='ppo' or algo='dqn'"
    )


_MODEL_CACHE: dict[tuple, object] = {}


def load_model(path: str | Path, algo: str = "auto", allow_pickle: bool = False):
    """A saved SB3 model (cached per file and modification time), or a clear error:
    FileNotFoundError for a missing file, ValueError for one that is not a usable model, fails
    its checksum (a shipped model, see :mod:`agents.checksums`) or, unless ``allow_pickle``,
    holds pickled objects other than the spaces, classes and schedules a model is made of.

    ``allow_pickle=True`` lets stable-baselines3 unpickle the file as it normally does, which runs
    any code the file contains: only for files you trust.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no stable-baselines3 model file at {path}")
    if algo not in ALGOS + ("auto",):
        raise ValueError(f"algo must be 'auto' or one of {list(ALGOS)}, got {algo!r}")
    if not isinstance(allow_pickle, bool):
        raise TypeError(f"allow_pickle must be True or False, got {allow_pickle!r}")
    check_model_file(path)  # before anything reads the file
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, algo, allow_pickle)
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    chosen = detect_algo(path) if algo == "auto" else algo
    objects = None if allow_pickle else safe_objects(path, _read_data(path))
    algo_class = {"ppo": stable_baselines3.PPO, "dqn": stable_baselines3.DQN}[chosen]
    try:
        model = algo_class.load(path, device="cpu", custom_objects=objects)
    except Exception as error:  # noqa: BLE001 - SB3 raises many kinds on a damaged file
        raise ValueError(
            f"{path} could not be loaded as a stable-baselines3 {chosen.upper()} model: {type(error).__name__}: {error}"
        ) from None
    space = model.observation_space
    if getattr(space, "shape", None) != (OBS_SIZE,) or getattr(model.action_space, "n", None) != 6:
        raise ValueError(
            f"{path}: the model's spaces ({space}, {model.action_space}) are not the roundabout's (Box({OBS_SIZE}), Discrete(6))"
        )
    _MODEL_CACHE[key] = model
    return model


def shipped_model_path(name: str) -> Path:
    """The file of a shipped model, "ppo" or "dqn", from the package data."""
    if name not in SHIPPED_MODELS:
        raise ValueError(f"no shipped model {name!r}; shipped: {sorted(SHIPPED_MODELS)}")
    path = Path(str(resources.files("agents") / "models" / SHIPPED_MODELS[name]))
    if not path.is_file():
        raise FileNotFoundError(
            f"the shipped {name} model {path} is missing from this installation of roundabout-env; reinstall it"
        )
    return path


class SB3Policy:
    """A saved stable-baselines3 model driving a car: ``make_policy("sb3", path=FILE)``.

    **Load only models you trust.** An SB3 zip stores part of the model as Python pickles, and
    stable-baselines3 loads it by unpickling them, which can run any code the file's author
    chose. By default this policy does not let it: the pickles are rebuilt by an unpickler that
    only makes gymnasium spaces, SB3 policy classes and schedules, torch activations and
    optimisers, numpy arrays and this package's input layer, and refuses a file that asks for
    anything else (see :func:`safe_objects`); SB3 reads the weights with
    ``torch.load(weights_only=True)``. What remains: those classes are still constructed with
    arguments from the file (a huge buffer size can exhaust memory), and ``allow_pickle=True``
    hands the file to SB3's own, unrestricted unpickling. The shipped ``ppo`` and ``dqn`` models are
    checked against the package's SHA-256 manifest before any of this (:mod:`agents.checksums`).

    Args:
        path: the model's .zip (as written by ``model.save`` or ``roundabout train-rl``).
        algo: "auto" (read from the file), "ppo" or "dqn".
        deterministic: greedy actions (True) or sampled ones (seeded by ``reset``).
        label: the policy's name in tables (default ``sb3:FILENAME``).
        allow_pickle: let SB3 unpickle the file without restriction (runs code from the file;
            only for a file you trust that the restricted loader refuses).
        allow_other_config: drive an env whose RoundaboutConfig differs from the one the model
            was trained on (warns instead of refusing; expect it to drive worse).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        algo: str = "auto",
        deterministic: bool = True,
        label: str | None = None,
        allow_pickle: bool = False,
        allow_other_config: bool = False,
    ):
        if path is None:
            raise ValueError("the sb3 policy needs path=FILE, a saved stable-baselines3 model (.zip)")
        if not isinstance(deterministic, bool):
            raise TypeError(f"the sb3 policy's deterministic must be True or False, got {deterministic!r}")
        self.path = Path(path)
        if not isinstance(allow_other_config, bool):
            raise TypeError(
                f"the sb3 policy's allow_other_config must be True or False, got {allow_other_config!r}"
            )
        self.model = load_model(self.path, algo, allow_pickle=allow_pickle)
        self.deterministic = deterministic
        self.allow_other_config = allow_other_config
        self.name = label or f"sb3:{self.path.name}"
        self.metadata = dict(getattr(self.model, "roundabout", None) or {})
        self._warned = False
        self._ready = False

    @cached_property
    def fingerprint(self) -> str:
        """SHA-256 of the model file (:func:`agents.policy.model_fingerprint`), hashed when first asked."""
        return sha256_file(self.path)

    def reset(self, agent: str, config: RoundaboutConfig, seed: int | None = None) -> None:
        check_config(config, self.name)
        if config.n_actions != self.model.action_space.n:
            raise ValueError(
                f"{self.name}: the model has {self.model.action_space.n} actions, the config {config.n_actions}"
            )
        trained_on = self.metadata.get("config_hash")
        if trained_on and trained_on != config.config_hash():
            message = (
                f"{self.name} ({self.path}) was trained on another RoundaboutConfig (hash {trained_on}; this env's is "
                f"{config.config_hash()}, e.g. older defaults)"
            )
            if not self.allow_other_config:
                raise ValueError(
                    f"{message}: retrain it for this config (roundabout train-rl), or pass "
                    "allow_other_config=True to drive it anyway"
                )
            if not self._warned:
                warnings.warn(f"{message}; expect it to drive worse", stacklevel=2)
                self._warned = True
        if not self.deterministic:
            self.model.set_random_seed(seed)
        self._ready = True

    def act(self, observation, info) -> int:
        check_reset(self._ready, self.name)
        array = check_observation(observation, self.name).astype(np.float32)
        check_info(info, self.name)
        action, _ = self.model.predict(array, deterministic=self.deterministic)
        return int(action)


def shipped_policy(name: str, **kwargs) -> SB3Policy:
    """A shipped model ("ppo" or "dqn") as a policy; takes SB3Policy's ``deterministic`` and ``label``."""
    fixed = sorted(set(kwargs) & {"path", "algo", "allow_pickle"})
    if fixed:
        raise TypeError(
            f"policy {name!r} is the shipped model and takes no {fixed}; for a model file of your own use "
            "make_policy('sb3', path=FILE)"
        )
    return SB3Policy(shipped_model_path(name), **{"algo": name, "label": name, **kwargs})
