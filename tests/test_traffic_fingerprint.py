"""Continuous traffic and the gap-acceptance driver drive exactly as before they were compiled.

The digests below were recorded by running this file's own digest functions on commit daf7368 (the
gap-acceptance driver in Python, one ``GapAcceptanceCar.decide`` per car, and ``TrafficSim.step``
before its compiled bookkeeping): ``PYTHONPATH=. python tests/test_traffic_fingerprint.py`` in a
checkout of that commit prints them. Each digest is a SHA-256 over every step's poses (float64
bytes) and actions, every vehicle's record, the queues and the deadlock events, or the driver's
``yielding`` flags, so a single different bit of any trajectory changes it.
"""

from __future__ import annotations

import hashlib

import numpy as np

import roundabout_env
from agents.drivers.gap_acceptance import GapAcceptancePolicy
from agents.registry import make_policy
from roundabout_env.traffic import TrafficSim
from roundabout_env.vector_env import RoundaboutVectorEnv

GAP = (("gap-acceptance", 1.0),)
#: (arrivals, seed) of the traffic runs: queues and stuck cars removed (400 veh/h/arm), a full
#: road of 32 rows with a short stuck timeout, gap-acceptance among random drivers (collisions,
#: off-road exits, markings), and agent cars among gap-acceptance drivers.
TRAFFIC_RUNS = (
    ({"flow": 400.0, "duration": 600.0, "mix": GAP}, 0),
    ({"flow": 900.0, "duration": 300.0, "mix": GAP, "capacity": 32, "stuck_timeout": 20.0}, 1),
    ({"flow": 600.0, "duration": 120.0, "mix": (("gap-acceptance", 0.5), ("random", 0.5))}, 3),
    ({"flow": 500.0, "duration": 120.0, "mix": (("agent", 0.3), ("gap-acceptance", 0.7))}, 2),
)
EXPECTED_TRAFFIC = (
    "0ded233f473676df3022d2afecdfcd12a033879ab8c04ac4907ee4392381c90f",
    "0ffc469713ac0a3c15400636f386f294a7948e40577b9bd5bc0e18448127e66b",
    "41cad4f0105b0d35379cc82330099a300d24e5f7a80a4194c8ff5a9f0c9f8a16",
    "bc278663c726c34a324b0b988b3f16a3892816fa40b51dcd84903da9a7076dd1",
)
EXPECTED_ENCOUNTERS = "d263e83f1fc8f8a810bc1146f65d5a06669513014082650415e1235b0e2f44ee"
EXPECTED_VECTOR = "c3f19e11f06b9b50288e6b40b685c941a5678dbf7f58bed15c1c658d57d93117"


def traffic_digest(arrivals: dict, seed: int) -> str:
    """The digest of a traffic run to its end; agent cars cycle through the actions by row and step."""
    sim = TrafficSim(arrivals)
    sim.reset(seed)
    digest = hashlib.sha256()
    while not sim.done:
        left = sim.step({row: (row + sim.step_count) % 6 for row in sim.agent_rows})
        digest.update(sim.traffic.poses[0].tobytes())
        digest.update(sim.traffic.last_action[0].tobytes())
        digest.update(repr(left).encode())
    records = [
        (
            v.index,
            v.arrival,
            v.entry_arm,
            v.exit_arm,
            v.driver,
            v.entered,
            v.ended,
            v.result,
            v.marking,
            v.row,
        )
        for v in sim.vehicles
    ]
    digest.update(repr((records, sim.queue_history, sim.deadlock_events)).encode())
    return digest.hexdigest()


def encounters_digest() -> str:
    """Two-car encounters (seeds 0-59, car_0 random, car_1 gap-acceptance) and four-car ones
    (seeds 0-19, every car gap-acceptance): every step's state and actions, and the flags."""
    digest = hashlib.sha256()
    for n_cars, seeds in ((2, range(60)), (4, range(20))):
        env = roundabout_env.parallel_env(config={"n_cars": n_cars})
        for seed in seeds:
            policies = {agent: GapAcceptancePolicy() for agent in env.possible_agents}
            if n_cars == 2:
                policies["car_0"] = make_policy("random")
            observations, infos = env.reset(seed=seed)
            for k, agent in enumerate(env.possible_agents):
                policies[agent].reset(agent, env.config, seed=seed * 10 + k)
            while env.agents:
                actions = {
                    agent: int(policies[agent].act(observations[agent], infos[agent])) for agent in env.agents
                }
                observations, _, _, _, infos = env.step(actions)
                digest.update(env.state_array.tobytes())
                digest.update(repr(sorted(actions.items())).encode())
            for policy in policies.values():
                if isinstance(policy, GapAcceptancePolicy):
                    digest.update(repr(policy.yielding).encode())
    return digest.hexdigest()


def vector_digest() -> str:
    """Eight copies of the vector env against gap-acceptance opponents (N = 3), car_0's seeded
    random actions, 400 steps with autoreset: every step's observations and rewards."""
    env = RoundaboutVectorEnv(num_envs=8, opponent="gap-acceptance", config={"n_cars": 3})
    observations, _ = env.reset(seed=7)
    rng = np.random.default_rng(7)
    digest = hashlib.sha256(observations.tobytes())
    for _ in range(400):
        observations, rewards, terminated, truncated, _ = env.step(rng.integers(0, 6, size=8))
        for array in (observations, rewards, terminated, truncated):
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def test_traffic_runs_are_the_recorded_ones():
    assert tuple(traffic_digest(arrivals, seed) for arrivals, seed in TRAFFIC_RUNS) == EXPECTED_TRAFFIC


def test_gap_acceptance_encounters_are_the_recorded_ones():
    assert encounters_digest() == EXPECTED_ENCOUNTERS


def test_gap_acceptance_vector_env_is_the_recorded_one():
    assert vector_digest() == EXPECTED_VECTOR


if __name__ == "__main__":
    print("EXPECTED_TRAFFIC =", tuple(traffic_digest(arrivals, seed) for arrivals, seed in TRAFFIC_RUNS))
    print("EXPECTED_ENCOUNTERS =", repr(encounters_digest()))
    print("EXPECTED_VECTOR =", repr(vector_digest()))
