"""The network's input layer (no trainable weights), saved with every model."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from roundabout_env.observations import OBS_SIZE, SLOT_SIZE


class RoundaboutFeatures(BaseFeaturesExtractor):
    """The network's input layer (no trainable weights): the observation's values divided by
    their Box bounds (so each is in [-1, 1]), followed by 9 values computed from them in the
    car's own frame, which a small MLP would otherwise have to learn to compute. The observation
    is any of the roundabout's layout (:mod:`roundabout_env.observations`): the two-car encounter's
    25 values, or 25 + 14·(K − 1) with K other cars (an encounter of K + 1 cars, the traffic view's
    K observed cars); the 9 values read its first 25, laid out alike for every K (the own car and
    the first other car's slot, in the traffic view the nearest):

    ======  =================================================================================
    25, 26  own route reference point, ahead and left of the car: tanh(d / 5 m)
    27, 28  the roundabout centre, ahead and left of the car, / bound
    29      distance of the car from the centre, / bound
    30, 31  other car's heading relative to own, cos and sin (0 when it has left)
    32, 33  other car's position ahead and left of the car: tanh(d / 10 m) (0 when it has left)
    ======  =================================================================================

    The scale is a buffer of the network, saved and loaded with it: a saved model takes the env's
    raw observations. Saved models (the shipped ones too) refer to this class as
    ``agents.rl.features.RoundaboutFeatures``: renaming or moving it breaks them.
    """

    EXTRA = 9

    def __init__(self, observation_space: gym.spaces.Box):
        shape = getattr(observation_space, "shape", None)
        if (
            not isinstance(observation_space, gym.spaces.Box)
            or len(shape) != 1
            or shape[0] < OBS_SIZE
            or (shape[0] - OBS_SIZE) % SLOT_SIZE
        ):
            raise ValueError(
                f"RoundaboutFeatures needs the roundabout's observations, a Box of {OBS_SIZE} + "
                f"{SLOT_SIZE}·m values (m = 0, 1, ...: the other cars beyond the first), got "
                f"{observation_space}"
            )
        super().__init__(observation_space, features_dim=shape[0] + self.EXTRA)
        bound = np.maximum(np.abs(observation_space.low), np.abs(observation_space.high)).astype(np.float32)
        bound[bound == 0] = 1.0
        self.register_buffer("scale", torch.as_tensor(1.0 / bound))
        self.position_bound = float(bound[0])

    def forward(self, obs):
        return torch.cat([obs * self.scale, own_frame_values(obs, self.position_bound)], dim=1)


def own_frame_values(obs, position_bound: float):
    """The 9 values of :class:`RoundaboutFeatures`' table, (..., 9), from observations (..., obs)
    of any number of cars (the first 25 values, own car and car slot 1, are laid out alike for
    every N); ``position_bound`` the bound of the position values [m]."""
    x, y, c, s = obs[..., 0], obs[..., 1], obs[..., 2], obs[..., 3]
    present = obs[..., 10]

    def own_frame(dx, dy):
        return dx * c + dy * s, -dx * s + dy * c

    ref_ahead, ref_left = own_frame(obs[..., 13] - x, obs[..., 14] - y)
    centre_ahead, centre_left = own_frame(-x, -y)
    oc, os_ = obs[..., 7], obs[..., 8]
    return torch.stack(
        [
            torch.tanh(ref_ahead / 5.0),
            torch.tanh(ref_left / 5.0),
            centre_ahead / position_bound,
            centre_left / position_bound,
            torch.sqrt(x * x + y * y) / position_bound,
            (oc * c + os_ * s) * present,
            (os_ * c - oc * s) * present,
            torch.tanh(obs[..., 11] / 10.0) * present,
            torch.tanh(obs[..., 12] / 10.0) * present,
        ],
        dim=-1,
    )
