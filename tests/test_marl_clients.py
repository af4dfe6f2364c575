"""The MARL libraries on the env as each one's docs show for PettingZoo envs: its own wrapper on
``roundabout_env.parallel_env()``, its checker, and a few hundred training steps.

SuperSuit, torchrl and Tianshou install with this package's pins (``pip install -e .[marl]``, which
README command 2 and CI run), so a missing one fails. RLlib (ray[rllib] 2.61 pins gymnasium 1.2.2),
BenchMARL (1.5.2 pins torchrl < 0.12) and AgileRL (2.58 pins pettingzoo < 1.27 and tensordict
0.13) run in venvs of their own (docs/marl.md, "The clients in venvs of their own", has the
commands); their tests skip, saying so, elsewhere.
"""

from __future__ import annotations

import functools
import importlib.util

import numpy as np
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


@pytest.mark.parametrize("n_cars", [2, 4])
def test_rllib_ppo_multi_agent_one_iteration(n_cars):
    """RLlib's ParallelPettingZooEnv on the raw env, one policy shared by all cars, one PPO
    training iteration (RLlib's "__all__" rule steps once more after a last step that ends one
    car by termination and the other by truncation: the env returns empty dicts then)."""
    # RLlib alone is outside the marl extra: ray[rllib] 2.61 pins gymnasium 1.2.2, so it runs in a
    # venv of its own (docs/marl.md) and is skipped, with that reason, everywhere else.
    pytest.importorskip(
        "ray.rllib", reason="ray[rllib] 2.61 pins gymnasium 1.2.2: a venv of its own, see docs/marl.md"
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
            .environment(
                "roundabout",
                env_config={"reward": "training", "max_cycles": 60, "config": {"n_cars": n_cars}},
            )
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
    assert set(result["env_runners"]["num_agent_steps_sampled"]) == set(roundabout_env.agent_names(n_cars))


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


def _parameters(module) -> list:
    return [p.detach().clone() for p in module.parameters()]


def _changed(before: list, module) -> bool:
    return any(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(before, module.parameters()))


if importlib.util.find_spec("benchmarl") is not None:  # at module level: BenchMARL pickles the task
    from benchmarl.environments.common import TaskClass
    from torchrl.data import Composite
    from torchrl.envs import PettingZooWrapper

    class BenchmarlRoundaboutTask(TaskClass):
        """The env as a BenchMARL task (BenchMARL's examples/extending/task): torchrl's
        PettingZooWrapper with the flat global state; the env's keyword arguments are the config."""

        def get_env_fun(self, num_envs, continuous_actions, seed, device):
            return lambda: PettingZooWrapper(
                roundabout_env.parallel_env(**self.config),
                categorical_actions=True,
                device=device,
                seed=seed,
                return_state=True,
                done_on_any=False,
            )

        def supports_continuous_actions(self):
            return False

        def supports_discrete_actions(self):
            return True

        def has_render(self, env):
            return False

        def max_steps(self, env):
            return self.config["max_cycles"]

        def group_map(self, env):
            return env.group_map

        def state_spec(self, env):
            return Composite({"state": env.observation_spec["state"].clone()})

        def action_mask_spec(self, env):
            return None

        def observation_spec(self, env):
            spec = env.observation_spec.clone()
            del spec["state"]
            for group in self.group_map(env):
                for key in list(spec[group].keys()):
                    if key != "observation":
                        del spec[group][key]
            return spec

        def info_spec(self, env):
            return None

        def action_spec(self, env):
            return env.full_action_spec

        @staticmethod
        def env_name():
            return "roundabout"


@pytest.mark.parametrize("n_cars", [2, 4])
def test_benchmarl_mappo_trains_on_the_absorbing_view(n_cars, tmp_path):
    """BenchMARL's way to a new environment (its examples/extending/task): a TaskClass whose
    get_env_fun wraps the env in torchrl's PettingZooWrapper, with the flat global state for the
    centralised critic; two MAPPO iterations of 200 frames. BenchMARL reads no agent mask, so it
    gets every car every step: the absorbing view (on the raw env with use_mask=True it runs too,
    but would train on the rows of cars that have left)."""
    pytest.importorskip(
        "benchmarl",
        reason="BenchMARL 1.5.2 pins torchrl < 0.12 (the marl extra has 0.15): a venv of its "
        "own, see docs/marl.md",
    )
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    torch.manual_seed(0)
    env_config = {"absorbing": True, "reward": "training", "max_cycles": 100, "config": {"n_cars": n_cars}}
    config = ExperimentConfig.get_from_yaml()
    config.loggers, config.evaluation, config.render, config.create_json = [], False, False, False
    config.on_policy_collected_frames_per_batch, config.on_policy_n_envs_per_worker = 200, 1
    config.on_policy_minibatch_size, config.on_policy_n_minibatch_iters = 100, 1
    config.max_n_frames, config.save_folder = 400, str(tmp_path)
    experiment = Experiment(
        task=BenchmarlRoundaboutTask(name="roundabout", config=env_config),
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
    )
    assert experiment.group_map == {"car": list(roundabout_env.agent_names(n_cars))}
    before = _parameters(experiment.policy)
    experiment.run()
    assert (experiment.total_frames, experiment.n_iters_performed) == (400, 2)
    assert _changed(before, experiment.policy)


@pytest.mark.parametrize("n_cars", [2, 4])
@pytest.mark.parametrize("algorithm", ["IPPO", "MADDPG"])
def test_agilerl_trains_ippo_and_maddpg(algorithm, n_cars):
    """AgileRL's multi-agent training loops (train_multi_agent_on_policy / _off_policy) on two
    envs in its AsyncPettingZooVecEnv, 400 steps. MADDPG takes the raw env (AgileRL puts -1 in
    the observations of cars that have left); IPPO passes those as NaN to its actor
    (placeholder_value=None), so it gets the absorbing view."""
    pytest.importorskip(
        "agilerl",
        reason="AgileRL 2.58 pins pettingzoo < 1.27 and tensordict 0.13 (the marl extra has 1.28 "
        "and 0.15): a venv of its own, see docs/marl.md",
    )
    import torch
    from agilerl.algorithms import IPPO, MADDPG
    from agilerl.components.replay_buffer import ReplayBuffer
    from agilerl.training.train_multi_agent_off_policy import train_multi_agent_off_policy
    from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    torch.manual_seed(0)
    kwargs = {"reward": "training", "max_cycles": 100, "config": {"n_cars": n_cars}}
    if algorithm == "IPPO":
        kwargs["absorbing"] = True
    env = AsyncPettingZooVecEnv([functools.partial(roundabout_env.parallel_env, **kwargs)] * 2)
    try:
        env.reset(seed=0)
        agent_ids = list(env.agents)
        assert agent_ids == list(roundabout_env.agent_names(n_cars))
        spaces = (
            [env.single_observation_space(agent) for agent in agent_ids],
            [env.single_action_space(agent) for agent in agent_ids],
        )
        common = {"max_steps": 400, "eval_steps": 50, "verbose": False}
        if algorithm == "IPPO":
            agent = IPPO(*spaces, agent_ids=agent_ids, learn_step=128, batch_size=64, update_epochs=1)
            before = _parameters(agent.actors)
            population, fitness = train_multi_agent_on_policy(
                env, "roundabout", algorithm, [agent], evo_steps=128, **common
            )
        else:
            agent = MADDPG(*spaces, agent_ids=agent_ids, batch_size=32, learn_step=20, vect_noise_dim=2)
            before = _parameters(agent.actors)
            population, fitness = train_multi_agent_off_policy(
                env,
                "roundabout",
                algorithm,
                [agent],
                ReplayBuffer(10_000),
                evo_steps=200,
                learning_delay=64,
                **common,
            )
    finally:
        env.close()
    assert population[0].steps >= 400
    assert np.isfinite(np.asarray(fitness, dtype=float)).all()
    assert _changed(before, population[0].actors)
