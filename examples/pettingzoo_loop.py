"""Both cars through PettingZoo's parallel API: the adaptive controller against a type-2 driver.

python examples/pettingzoo_loop.py
"""

import roundabout_env
from agents import make_policy
from roundabout_env import RESULT_NAMES

env = roundabout_env.parallel_env()
observations, infos = env.reset(seed=0)
policies = {"car_0": make_policy("adaptive"), "car_1": make_policy("level2")}
for agent, policy in policies.items():
    policy.reset(agent, env.config, seed=0)

total = {agent: 0.0 for agent in env.agents}
while env.agents:
    actions = {agent: policies[agent].act(observations[agent], infos[agent]) for agent in env.agents}
    observations, rewards, terminations, truncations, infos = env.step(actions)
    for agent, reward in rewards.items():
        total[agent] += reward
        if terminations[agent] or truncations[agent]:
            print(f"{agent} done at step {env.step_count}: {RESULT_NAMES[infos[agent]['result']]}")

print("outcome:", env.outcome)
print("return per car:", {agent: round(value, 1) for agent, value in total.items()})
print("adaptive controller's belief history P2(t):", [round(p, 2) for p in policies["car_0"].beliefs])
