"""Warm start from demonstrations: imitation of a teacher, DAgger rounds, DQfD for DQN.

The reason for it is in the :mod:`agents.rl` docstring.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import stable_baselines3
import torch

from agents.rl.model_file import clear_model_cache
from agents.rl.policy import SB3Policy
from agents.rl.settings import TrainSettings
from agents.rl.training_env import make_training_env
from roundabout_env import encounter_seeds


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
    from agents.registry import make_policy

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
    from agents.experiments.parallel import imap_ordered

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
        workers=min(settings.processes, len(jobs)),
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
        clear_model_cache()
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
