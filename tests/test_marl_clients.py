"""The MARL libraries on the env as each one's docs show for PettingZoo envs: its own wrapper on
``roundabout_env.parallel_env()``, its checker, and a few hundred training steps.

SuperSuit, torchrl and Tianshou install with this package's pins (``pip install -e .[marl]``, which
README command 2 and CI run), so a missing one fails. RLlib (ray[rllib] 2.61 pins gymnasium 1.2.2)
runs in a venv of its own (README, "Multi-agent RL"); its test skips, saying so, elsewhere.
"""

from __future__ import annotations

import importlib.util

import pytest

import roundabout_env
from roundabout_env import Action

pytestmark = pytest.mark.slow


def require(module: str):
    """The client ``module``, one of the ``marl`` extra's, which README command 2 and CI install:
    missing, it is a failure that says how to install it, not a skip."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        pytest.fail(f"{module} does not import ({error}); install the marl extra: pip install -e .[marl]")


@pytest.mark.parametrize("n_cars", [2, 4])
def test_supersuit_and_sb3_ppo_train_on_the_absorbing_view(n_cars):
    """PettingZoo's SB3 tutorial: pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1 into PPO, one
    shared policy for all cars. Cars leave, so the absorbing view stands in for black_death_v3
    (whose done test never fires in SuperSuit 3.11)."""
    ss = require("supersuit")
    sb3 = require("stable_baselines3")
    from stable_baselines3.common.vec_env import VecCheckNan

    env = roundabout_env.parallel_env(absorbing=True, reward="training", config={"n_cars": n_cars})
    env.reset(seed=0)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    assert venv.num_envs == 2 * n_cars
    venv = VecCheckNan(venv, raise_exception=True)  # SB3's check of every observation and reward
    model = sb3.PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (2 * n_cars,) and set(actions.tolist()) <= set(range(6))


@pytest.mark.parametrize("n_cars", [2, 4])
def test_torchrl_pettingzoo_wrapper_checks_and_a_mappo_step(n_cars):
    """torchrl's PettingZooWrapper on the raw env (use_mask: cars leave; done_on_any=False: the
    episode ends with the last car), check_env_specs, then one MAPPO update (shared actor on each
    car's observation, centralised critic) on 200 collected frames."""
    require("torchrl")
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    env = PettingZooWrapper(
        roundabout_env.parallel_env(reward="training", config={"n_cars": n_cars}),
        use_mask=True,
        done_on_any=False,
        return_state=True,
        seed=0,
    )
    check_env_specs(env)
    group = "car"
    assert env.group_map == {group: list(roundabout_env.agent_names(n_cars))}
    assert env.observation_spec["state"].shape[-1] == 13 * n_cars
    size = env.observation_spec[group, "observation"].shape[-1]

    def mlp(outputs, centralised):
        return MultiAgentMLP(
            size, outputs, n_agents=n_cars, centralised=centralised, share_params=True, depth=1
        )

    actor = ProbabilisticActor(
        TensorDictModule(mlp(6, False), in_keys=[(group, "observation")], out_keys=[(group, "logits")]),
        spec=env.full_action_spec[group, "action"],
        in_keys={"logits": (group, "logits")},
        out_keys=[(group, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    critic = TensorDictModule(
        mlp(1, True), in_keys=[(group, "observation")], out_keys=[(group, "state_value")]
    )
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, entropy_coeff=0.01)
    loss.set_keys(
        reward=(group, "reward"),
        action=(group, "action"),
        value=(group, "state_value"),
        done=(group, "done"),
        terminated=(group, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
    optimiser = torch.optim.Adam(loss.parameters(), 3e-4)
    before = [p.detach().clone() for p in actor.parameters()]
    frames = 0
    for data in Collector(env, actor, frames_per_batch=100, total_frames=200):
        frames += data.numel()
        assert data[group, "observation"].shape[-2:] == (n_cars, size)
        with torch.no_grad():
            loss.value_estimator(
                data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        terms = loss(data)
        total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
        assert torch.isfinite(total)
        optimiser.zero_grad()
        total.backward()
        optimiser.step()
    assert frames == 200
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.parameters()))


def test_rllib_ppo_multi_agent_one_iteration():
    """RLlib's ParallelPettingZooEnv on the raw env, one policy shared by both cars, one PPO
    training iteration (RLlib's "__all__" rule steps once more after a last step that ends one
    car by termination and the other by truncation: the env returns empty dicts then)."""
    # RLlib alone is outside the marl extra: ray[rllib] 2.61 pins gymnasium 1.2.2, so it runs in a
    # venv of its own (README, "Multi-agent RL") and is skipped, with that reason, everywhere else.
    pytest.importorskip(
        "ray.rllib", reason="ray[rllib] pins gymnasium 1.2.2: a venv of its own, see the README"
    )
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    register_env("roundabout", lambda config: ParallelPettingZooEnv(roundabout_env.parallel_env(**config)))
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True)
    try:
        config = (
            PPOConfig()
            .environment("roundabout", env_config={"reward": "training", "max_cycles": 60})
            .env_runners(num_env_runners=0)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
            .training(train_batch_size=200, minibatch_size=100, num_epochs=1)
            .debugging(seed=0)
        )
        algo = config.build_algo()
        result = algo.train()
        algo.stop()
    finally:
        ray.shutdown()
    assert result["env_runners"]["num_env_steps_sampled"] >= 200


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tianshou_pettingzoo_env_plays_whole_encounters_on_the_absorbing_view(seed):
    """Tianshou's PettingZooEnv (AEC) ends an episode at the first agent it finds done: on the
    absorbing view with done="end" it plays the encounter until the last car finishes (on the raw
    env it stops when car_0 does)."""
    require("tianshou")
    from tianshou.env import PettingZooEnv

    aec = roundabout_env.env(absorbing="end")
    raw = aec.unwrapped  # the RoundaboutParallelEnv inside
    env = PettingZooEnv(aec)
    observation, info = env.reset(seed=seed)
    done, turns = False, 0
    while not done:
        assert observation["agent_id"] in raw.possible_agents and all(observation["mask"])
        observation, rewards, terminated, truncated, info = env.step(int(Action.MAINTAIN))
        done, turns = terminated or truncated, turns + 1
    assert raw.outcome is not None  # every car finished: the encounter's outcome
    assert None not in raw.results.values()
    assert len(rewards) == 2 and turns >= 2 * raw.step_count
