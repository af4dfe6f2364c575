"""RL baselines with stable-baselines3: training on the Gymnasium view, and saved models as policies.

Modules: :mod:`~agents.rl.policy` (a saved model driving a car), :mod:`~agents.rl.model_file` (checked,
safe loading), :mod:`~agents.rl.features` (the input layer), :mod:`~agents.rl.training_env` (the training
reward), :mod:`~agents.rl.settings`, :mod:`~agents.rl.warm_start` and :mod:`~agents.rl.training`. Driving
a saved model imports none of the training modules.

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
* **Training reward** (:class:`TrainingReward`, a wrapper; the env is unchanged): the paper's
  stage reward with the level of φ3 replaced by its change, a bonus at the objective and a
  penalty for car_0's episode ending any other way, times 0.01; the formula, its reasons and its
  scale are in :mod:`roundabout_env.training_reward` (the parallel env gives the same reward per
  car with ``reward="training"``). SB3's ``Monitor`` wraps this wrapper, so
  ``rollout/ep_rew_mean`` and the evaluations are returns of the training reward.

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

import importlib

try:
    import stable_baselines3  # noqa: F401  (checked once here for every module of the package)

    from agents.torch_threads import import_torch

    import_torch()
except ImportError as _error:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        f"RL baselines need stable-baselines3 and torch: pip install 'roundabout-env[rl]' ({_error})"
    ) from _error

#: Public names of the package and the module defining each, imported on first use (PEP 562), so
#: that ``agents.rl.SB3Policy`` does not import the training code. Saved models store the input
#: layer as ``agents.rl.RoundaboutFeatures``, resolved through this table.
_NAMES = {
    "RoundaboutFeatures": "features",
    "TrainingReward": "training_env",
    "make_env": "training_env",
    "make_training_env": "training_env",
    "TrainSettings": "settings",
    "OPPONENTS": "settings",
    "EVAL_SEED_OFFSET": "settings",
    "train": "training",
    "SameEncountersEval": "training",
    "DQfD": "warm_start",
    "collect_demonstrations": "warm_start",
    "warm_start": "warm_start",
    "ALGOS": "model_file",
    "SHIPPED_MODELS": "model_file",
    "detect_algo": "model_file",
    "load_model": "model_file",
    "safe_objects": "model_file",
    "shipped_model_path": "model_file",
    "SB3Policy": "policy",
    "shipped_policy": "policy",
}
__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module 'agents.rl' has no attribute {name!r}")
    return getattr(importlib.import_module(f"agents.rl.{_NAMES[name]}"), name)
