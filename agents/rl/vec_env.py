"""SB3 on the vector env: :class:`SB3VectorEnv`, a stable-baselines3 ``VecEnv`` over a
:class:`roundabout_env.vector_env.RoundaboutVectorEnv` (SAME_STEP autoreset), so that PPO and DQN
step B encounters in one call, without worker processes (``roundabout train-rl --vec-env batched``,
the default).
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from agents.registry import make_driver
from agents.rl.training_env import BatchedTrainingReward
from roundabout_env.vector_env import RoundaboutVectorEnv

#: The per-copy info keys handed to SB3 where an episode ended.
_END_KEYS = ("result", "outcome", "is_success")


class SB3VectorEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium vector env of this package (a RoundaboutVectorEnv in
    SAME_STEP mode, possibly inside :class:`~agents.rl.training_env.BatchedTrainingReward`).

    SB3's conventions: ``reset()`` returns observations only (seeds from :meth:`seed`, copy i
    gets seed + i, as ``DummyVecEnv``); ``step_wait()`` returns (observations float32 (B, 25),
    rewards float32 (B,), dones bool (B,), a list of B info dicts), the copies whose episode ended
    already reset, their last observation in ``info["terminal_observation"]``, with
    ``info["TimeLimit.truncated"]`` and the episode's ``result``, ``outcome`` and ``is_success``.
    """

    def __init__(self, env):
        if env.unwrapped.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                "SB3VectorEnv needs a vector env with autoreset_mode=AutoresetMode.SAME_STEP (SB3 resets a "
                f"finished env within the step), got {env.unwrapped.autoreset_mode}"
            )
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        observations, infos = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{"encounter_seed": int(seed)} for seed in infos["encounter_seed"]]
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs).astype(np.int64)

    def step_wait(self):
        observations, rewards, terminated, truncated, infos = self.env.step(self._actions)
        dones = terminated | truncated
        out = [{} for _ in range(self.num_envs)]
        if dones.any():
            ended = infos["final_info"]
            for copy in np.flatnonzero(dones):
                info = out[copy]
                info["terminal_observation"] = infos["final_obs"][copy]
                info["TimeLimit.truncated"] = bool(truncated[copy] and not terminated[copy])
                for key in _END_KEYS:
                    if key in ended:
                        info[key] = ended[key][copy]
        return observations, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.env.close()

    def get_images(self):
        return list(self.env.render())

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env.unwrapped, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        raise AttributeError("SB3VectorEnv: the copies share one env object; set_attr is not supported")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise AttributeError("SB3VectorEnv: the copies share one env object; env_method is not supported")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def make_batched_training_env(
    num_envs: int, opponent: str = "mixed", threads: int = 1, reward: dict | None = None
) -> SB3VectorEnv:
    """The batched training env of ``train-rl``: ``num_envs`` copies against the batched
    ``opponent`` (``threads`` numba threads), inside the training reward (``reward``: the
    :class:`BatchedTrainingReward` arguments), as an SB3 VecEnv."""
    venv = RoundaboutVectorEnv(
        num_envs=num_envs,
        opponent=make_driver(opponent, threads=threads),
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    return SB3VectorEnv(BatchedTrainingReward(venv, **(reward or {})))
