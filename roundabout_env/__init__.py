"""roundabout-env: the two-car roundabout game of Tian et al. (CDC 2018) for PettingZoo and Gymnasium,
and its N-car generalisation (``config={"n_cars": N}``, 1 to 8; docs/traffic_core.md).

import roundabout_env
env = roundabout_env.parallel_env()                        # PettingZoo, both cars
env = roundabout_env.parallel_env(config={"n_cars": 4})    # four cars
env = gymnasium.make("roundabout_env/Roundabout-v0")       # Gymnasium, car_0 vs a policy
envs = gymnasium.make_vec("roundabout_env/Roundabout-v0", num_envs=256)  # 256 copies in one call
env = gymnasium.make("roundabout_env/RoundaboutTraffic-v0")  # an ego in continuous traffic
env = roundabout_env.traffic_env.traffic_parallel_env()   # PettingZoo, cars joining and leaving
"""

from gymnasium.envs.registration import register, registry

from .actions import Action
from .config import RoundaboutConfig
from .core import Traffic
from .env import (
    CAR_RESULTS,
    NO_OUTCOME,
    OUTCOMES,
    RESULT_NAMES,
    RoundaboutParallelEnv,
    env,
    parallel_env,
    raw_env,
)
from .features import FEATURE_NAMES, Feature
from .geometry import RoadGeometry
from .model import RoundaboutModel
from .names import AGENTS, agent_names
from .scenarios import SCENARIOS
from .seeds import EncounterSeeds, encounter_seeds

__version__ = "0.1.0"

ENV_ID = "roundabout_env/Roundabout-v0"
#: Continuous traffic, one ego among cars of a driver mix (roundabout_env/traffic_gym_env.py).
TRAFFIC_ENV_ID = "roundabout_env/RoundaboutTraffic-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="roundabout_env.gym_env:RoundaboutGymEnv",
        vector_entry_point="roundabout_env.vector_env:RoundaboutVectorEnv",
    )
if TRAFFIC_ENV_ID not in registry:
    register(id=TRAFFIC_ENV_ID, entry_point="roundabout_env.traffic_gym_env:TrafficGymEnv")

__all__ = [
    "AGENTS",
    "Action",
    "CAR_RESULTS",
    "ENV_ID",
    "EncounterSeeds",
    "FEATURE_NAMES",
    "Feature",
    "NO_OUTCOME",
    "OUTCOMES",
    "RESULT_NAMES",
    "RoadGeometry",
    "RoundaboutConfig",
    "RoundaboutModel",
    "RoundaboutParallelEnv",
    "SCENARIOS",
    "TRAFFIC_ENV_ID",
    "Traffic",
    "agent_names",
    "encounter_seeds",
    "env",
    "parallel_env",
    "raw_env",
]
