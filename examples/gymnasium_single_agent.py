"""The single-agent Gymnasium view: you drive car_0, the paper's random-type level-k driver
drives car_1. A random agent here; any Gymnasium/SB3 agent plugs in the same way.

    python examples/gymnasium_single_agent.py
"""

import gymnasium

import roundabout_env  # noqa: F401  (registers "roundabout_env/Roundabout-v0")

env = gymnasium.make("roundabout_env/Roundabout-v0")  # opponent="mixed" by default
observation, info = env.reset(seed=0)
print("observation", observation.shape, "actions", env.action_space)
print(f"car_1 is a level-{env.unwrapped.opponent.k} driver this episode")
done, episode_return = False, 0.0
while not done:
    action = env.action_space.sample()
    observation, reward, terminated, truncated, info = env.step(action)
    episode_return += reward
    done = terminated or truncated
print("car_0's result:", info["result"], "| outcome:", info["outcome"], "| return:", round(episode_return, 1))
print("features of the last state (collision, off_road, distance, safety, marking, speed):", info["features"])
