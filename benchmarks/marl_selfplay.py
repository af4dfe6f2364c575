"""MARL self-play benchmark: MAPPO with torchrl, one policy shared by every car, on
``roundabout_env.parallel_env(reward="training")``; then the trained policy as car_0 against the
paper's mixed opponent on the encounters of ``roundabout reproduce``, paired with other egos.

    python benchmarks/marl_selfplay.py train --cars 2 --steps 200000 --seed 0 --out runs/marl2
    python benchmarks/marl_selfplay.py evaluate --model runs/marl2/policy.pt --episodes 1000 \\
        --ego adaptive,ppo --out runs/marl2/test

**Why torchrl, and how.** torchrl's ``PettingZooWrapper`` takes the raw env
(``use_mask=True``: cars leave; ``done_on_any=False``: the episode ends with the last car;
``return_state=True``: the flat global state), as the README shows. The loop follows torchrl's
multi-agent PPO tutorial and its ``examples/multiagent/mappo_ippo.py``: a ``Collector`` of
``--frames-per-batch`` env steps, GAE over the batch, ``--epochs`` passes of ``ClipPPOLoss`` over
shuffled minibatches (``SamplerWithoutReplacement``), gradient clipping. The actor is
:class:`agents.rl.selfplay_policy.SelfPlayActor` (shared parameters: one MLP on each car's own
observation); the critic is torchrl's ``MultiAgentMLP`` with ``centralised=True`` (MAPPO: each
car's value from every car's observation; ``--critic ippo`` gives each car a critic of its own
observation). A car that has finished is masked (``loss_mask_key = ("car", "mask")``): its
steps after its end, zero reward with a stale observation, enter no loss term. SuperSuit + SB3
(about 1,500 agent-steps/s in issue 25's measurement; not measured here) was not needed for a
useful budget: torchrl trained at 100-140 env steps/s on one core beside other work (printed as
it trains), so a 28-minute two-car run reached 162k env steps and 91 % success against the mixed
opponent (docs/marl.md). About 94 % of a torchrl rollout is torchrl's wrapper, not the env
(``benchmarks/torchrl_overhead.py``): SB3's faster loop is the way to a larger budget.

**Warm start.** Trained from scratch, the single-agent PPO of ``roundabout train-rl`` reached no
objective in 100k steps (README, "RL baselines"), so by default the shared actor first imitates
the level-1 driver, as ``train-rl`` does: ``--demo-episodes`` self-play encounters of level-1 in
every car, each car's (observation, action) pairs, ``--demo-epochs`` of cross-entropy, then
``--dagger-rounds`` rounds in which the actor drives every car and level-1 labels the states it
visits. ``--demo-episodes 0`` is pure RL.

**Checkpoints and resume.** After every batch ``OUT/checkpoint.pt`` holds the actor, the critic,
the optimiser, the counters and the curve; a rerun with the same settings (``OUT/train.json``)
(``--steps`` may differ: a larger budget trains on) continues from it, the env restarting
from the seed's first encounter (so not bit-identical to an uninterrupted run); other settings
stop with an error (``--overwrite`` starts afresh). Every ``--eval-every`` env steps the
deterministic actor drives car_0 against mixed opponents on
``--eval-episodes`` encounters from seed ``1_000_003 + seed`` (apart from the test encounters
0..999): a row of ``OUT/eval.csv`` (``roundabout plot-training`` draws it) and, when best so far,
``OUT/best_policy.pt``. ``OUT/policy.pt`` is the last actor. Both are
:mod:`agents.rl.selfplay_policy` files: the weights with the config, its hash, the package
version, these settings and the progress (``make_policy("selfplay", path=...)``).

**Evaluation.** ``evaluate`` plays the model file (``selfplay:path=FILE``) and each ``--ego`` as
car_0 on encounters 0..N-1 against the mixed opponent, as ``roundabout reproduce`` does (the same
seeds, the same records: :func:`agents.experiments.encounters.run_encounters`, resumable in
``OUT``), and prints each one's success with its 95 % Wilson interval and the paired comparison
with the first ``--ego`` (discordant pairs, exact sign test).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

#: Evaluations during training start at encounter seed + this (as ``train-rl``'s do).
EVAL_SEED_OFFSET = 1_000_003
#: Demonstration encounters start at seed + this, apart from the evaluation and test ones.
DEMO_SEED_OFFSET = 2_000_003
GROUP = "car"


@dataclass(frozen=True)
class SelfPlaySettings:
    """Every knob of a training run (the flags of ``train``; saved with the model)."""

    cars: int = 2
    steps: int = 200_000  # env steps (each one step of every car still driving)
    seed: int = 0
    critic: str = "mappo"  # "mappo" (centralised) or "ippo"
    hidden: str = "256,256"
    frames_per_batch: int = 2048
    epochs: int = 5
    minibatch: int = 256
    lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.99
    lmbda: float = 0.95
    clip: float = 0.2
    entropy: float = 0.003
    max_grad_norm: float = 1.0
    demo_episodes: int = 100
    demo_epochs: int = 30
    dagger_rounds: int = 2
    eval_every: int = 20_000
    eval_episodes: int = 50

    def config(self):
        from roundabout_env.config import coerce_config

        return coerce_config({"n_cars": self.cars})

    def hidden_sizes(self) -> tuple[int, ...]:
        return tuple(int(size) for size in self.hidden.split(","))


def check_settings(settings: SelfPlaySettings) -> None:
    """A ValueError naming the first bad setting."""
    for name in ("steps", "frames_per_batch", "epochs", "minibatch", "eval_every", "eval_episodes"):
        if getattr(settings, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(settings, name)}")
    if settings.critic not in ("mappo", "ippo"):
        raise ValueError(f"--critic must be mappo or ippo, got {settings.critic!r}")
    if not (2 <= settings.cars <= 8):
        raise ValueError(f"--cars must be 2 to 8, got {settings.cars}")
    try:
        sizes = settings.hidden_sizes()
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1:
        raise ValueError(
            f"--hidden must be comma-separated layer widths, e.g. 256,256, got {settings.hidden!r}"
        )


# --- training ------------------------------------------------------------------------------------


def demonstrations(config, episodes: int, seed: int, actor=None):
    """(observations float32 (M, obs), actions int64 (M,)) of every car of ``episodes`` self-play
    encounters from seed ``seed + DEMO_SEED_OFFSET``, labelled by the level-1 driver: driven by
    level-1 in every car, or, given an ``actor``, by the actor's most likely actions (a DAgger
    round: level-1 labels the states the actor visits)."""
    import numpy as np
    import torch

    import roundabout_env
    from agents.experiments.runner import start_encounter
    from agents.registry import make_policy

    env = roundabout_env.parallel_env(config=config)
    labellers = {agent: make_policy("level1") for agent in env.possible_agents}
    observations, actions = [], []
    for episode in range(episodes):
        obs, infos = start_encounter(env, labellers, seed + DEMO_SEED_OFFSET + episode)
        while env.agents:
            labels = {agent: labellers[agent].act(obs[agent], infos[agent]) for agent in env.agents}
            observations += [obs[agent] for agent in env.agents]
            actions += list(labels.values())
            if actor is not None:
                with torch.no_grad():
                    chosen = actor(torch.as_tensor(np.stack([obs[agent] for agent in env.agents])))
                labels = dict(zip(env.agents, chosen.argmax(-1).tolist()))
            obs, _, _, _, infos = env.step(labels)
    return np.asarray(observations, dtype=np.float32), np.asarray(actions, dtype=np.int64)


def imitate(actor, observations, actions, epochs: int, seed: int) -> float:
    """Fit ``actor`` to the demonstrations by cross-entropy (Adam 1e-3, batches of 256); returns
    the share of demonstrated actions it then picks."""
    import torch

    x, y = torch.as_tensor(observations), torch.as_tensor(actions)
    optimiser = torch.optim.Adam(actor.parameters(), 1e-3)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for batch in torch.randperm(len(x), generator=generator).split(256):
            loss = torch.nn.functional.cross_entropy(actor(x[batch]), y[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        return float((actor(x).argmax(-1) == y).float().mean())


def evaluate_actor(actor, config, episodes: int, first_seed: int) -> float:
    """Success rate of the deterministic ``actor`` as car_0 against mixed opponents on
    encounters ``first_seed`` .. ``first_seed + episodes - 1``."""
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    class InMemory:  # the SelfPlayPolicy of an actor not yet saved
        name = "selfplay (training)"

        def reset(self, agent, config, seed=None):
            pass

        def act(self, observation, info):
            import torch

            with torch.no_grad():
                return int(actor(torch.as_tensor(observation)).argmax())

    env = roundabout_env.parallel_env(config=config)
    wins = 0
    for seed in range(first_seed, first_seed + episodes):
        policies = {"car_0": InMemory(), **{agent: make_policy("mixed") for agent in env.possible_agents[1:]}}
        wins += run_episode(env, policies, seed=seed).outcome == "success"
    return wins / episodes


def build(settings: SelfPlaySettings):
    """(env, actor module, policy, critic, loss, optimiser) of a run."""
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    import roundabout_env
    from agents.rl.selfplay_policy import SelfPlayActor

    config = settings.config()
    env = PettingZooWrapper(
        roundabout_env.parallel_env(reward="training", config=config),
        use_mask=True,
        done_on_any=False,
        return_state=True,
        seed=settings.seed,
    )
    actor = SelfPlayActor(config, settings.hidden_sizes())
    policy = ProbabilisticActor(
        TensorDictModule(actor, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "logits")]),
        spec=env.full_action_spec[GROUP, "action"],
        in_keys={"logits": (GROUP, "logits")},
        out_keys=[(GROUP, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )

    class ScaledCritic(torch.nn.Module):  # the observations scaled as the actor scales them
        def __init__(self):
            super().__init__()
            self.register_buffer("scale", actor.scale.clone())
            self.mlp = MultiAgentMLP(
                actor.scale.shape[0],
                1,
                n_agents=config.n_cars,
                centralised=settings.critic == "mappo",
                share_params=True,
                depth=len(settings.hidden_sizes()),
                num_cells=settings.hidden_sizes()[0],
                activation_class=torch.nn.Tanh,
            )

        def forward(self, observation):
            return self.mlp(observation * self.scale)

    critic = TensorDictModule(
        ScaledCritic(), in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")]
    )
    loss = ClipPPOLoss(
        actor_network=policy,
        critic_network=critic,
        clip_epsilon=settings.clip,
        entropy_coeff=settings.entropy,
        normalize_advantage=True,
    )
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
        sample_log_prob=(GROUP, "action_log_prob"),
    )
    loss.loss_mask_key = (GROUP, "mask")  # no loss on a car's steps after it finished
    loss.make_value_estimator(ValueEstimators.GAE, gamma=settings.gamma, lmbda=settings.lmbda)
    optimiser = torch.optim.Adam(
        [
            {"params": list(actor.parameters()), "lr": settings.lr},
            {"params": list(critic.parameters()), "lr": settings.critic_lr},
        ]
    )
    return env, actor, policy, critic, loss, optimiser


def batch_episodes(data) -> tuple[int, int, float]:
    """(finished encounters, successes among them, mean return per car of those) in a batch."""
    import torch

    ended = data["next", "done"].reshape(-1)
    # the outcome is in the info of the cars still driving at the last step (a car that left
    # before has a zero info, and 0 is the code of success)
    outcome = data["next", GROUP, "info", "outcome"].masked_fill(~data[GROUP, "mask"], -1)
    outcomes = outcome.max(-1).values.reshape(-1)[ended]
    rewards = data["next", GROUP, "reward"].squeeze(-1)  # (T, N)
    returns = torch.cumsum(rewards.sum(-1), 0)[ended]
    starts = torch.cat([returns.new_zeros(1), returns[:-1]])
    per_car = ((returns - starts) / rewards.shape[-1]).tolist()
    # the first encounter of a batch may have started in the last one: its return is a part
    mean = sum(per_car[1:]) / (len(per_car) - 1) if len(per_car) > 1 else float("nan")
    return int(ended.sum()), int((outcomes == 0).sum()), mean


def train(settings: SelfPlaySettings, out: Path, overwrite: bool) -> None:
    import numpy as np
    import torch
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement

    from agents.rl.selfplay_policy import save_actor
    from agents.torch_threads import import_torch

    import_torch()  # one torch thread (agents/torch_threads.py)
    check_settings(settings)
    out.mkdir(parents=True, exist_ok=True)
    # train.json as train-rl writes it: roundabout plot-training reads the episodes per evaluation
    settings_file, checkpoint_file = out / "train.json", out / "checkpoint.pt"
    if overwrite:
        for path in (settings_file, checkpoint_file, out / "eval.csv", out / "train.csv"):
            path.unlink(missing_ok=True)
    if settings_file.is_file():
        saved = json.loads(settings_file.read_text())["settings"]
        if {**saved, "steps": settings.steps} != asdict(settings):  # the budget may grow
            raise SystemExit(
                f"{out} holds a run of other settings ({settings_file}); use another --out or --overwrite"
            )
    settings_file.write_text(json.dumps({"settings": asdict(settings)}, indent=1) + "\n")
    torch.manual_seed(settings.seed)
    config = settings.config()
    env, actor, policy, critic, loss, optimiser = build(settings)
    state = {"frames": 0, "batches": 0, "seconds": 0.0, "evaluations": [], "curve": [], "demo": None}
    if checkpoint_file.is_file():
        saved = torch.load(checkpoint_file, weights_only=False)  # our own file, written below
        actor.load_state_dict(saved["actor"])
        critic.load_state_dict(saved["critic"])
        optimiser.load_state_dict(saved["optimiser"])
        torch.set_rng_state(saved["rng"])
        state = saved["state"]
        print(f"resuming {out} at {state['frames']} env steps", flush=True)
    elif settings.demo_episodes:
        start = time.perf_counter()
        observations, actions = demonstrations(config, settings.demo_episodes, settings.seed)
        agreement = imitate(actor, observations, actions, settings.demo_epochs, settings.seed)
        rounds = []
        for round_ in range(1, settings.dagger_rounds + 1):
            more = demonstrations(config, settings.demo_episodes, settings.seed + round_ * 100_000, actor)
            observations, actions = (
                np.concatenate([observations, more[0]]),
                np.concatenate([actions, more[1]]),
            )
            agreement = imitate(actor, observations, actions, settings.demo_epochs, settings.seed + round_)
            rounds.append(agreement)
            print(
                f"DAgger round {round_}: {len(actions)} labelled states, agreement {agreement:.1%}",
                flush=True,
            )
        state["demo"] = {
            "pairs": len(actions),
            "agreement": agreement,
            "dagger_agreement": rounds,
            "seconds": time.perf_counter() - start,
            "success": evaluate_actor(
                actor, config, settings.eval_episodes, settings.seed + EVAL_SEED_OFFSET
            ),
        }
        print(
            f"warm start: {len(actions)} level-1 labels, agreement {agreement:.1%}, "
            f"eval success {state['demo']['success']:.0%} ({state['demo']['seconds']:.0f} s)",
            flush=True,
        )

    def made_with() -> dict:
        return {
            "settings": asdict(settings),
            "frames": state["frames"],
            "seconds": state["seconds"],
            "demo": state["demo"],
            "torch": str(torch.__version__),
            "command": " ".join(sys.argv),
        }

    def save_checkpoint() -> None:
        temporary = checkpoint_file.with_suffix(".tmp")
        torch.save(
            {
                "actor": actor.state_dict(),
                "critic": critic.state_dict(),
                "optimiser": optimiser.state_dict(),
                "rng": torch.get_rng_state(),
                "state": state,
            },
            temporary,
        )
        temporary.replace(checkpoint_file)

    def write_csv(name: str, rows: list[dict]) -> None:
        if rows:
            with open(out / name, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)

    def evaluate_now() -> None:
        rate = evaluate_actor(actor, config, settings.eval_episodes, settings.seed + EVAL_SEED_OFFSET)
        best = max((row["success_rate"] for row in state["evaluations"]), default=-1.0)
        state["evaluations"].append({"timesteps": state["frames"], "success_rate": rate})
        save_actor(out / "policy.pt", actor, config, made_with())
        if rate > best:
            shutil.copyfile(out / "policy.pt", out / "best_policy.pt")
        write_csv("eval.csv", state["evaluations"])
        print(
            f"eval @ {state['frames']} env steps: success {rate:.0%} over {settings.eval_episodes}",
            flush=True,
        )

    if not state["evaluations"]:
        evaluate_now()
    remaining = settings.steps - state["frames"]
    if remaining <= 0:
        print(f"{out}: {state['frames']} env steps done already")
        return
    collector = Collector(
        env,
        policy,
        frames_per_batch=settings.frames_per_batch,
        total_frames=math.ceil(remaining / settings.frames_per_batch) * settings.frames_per_batch,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(settings.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=settings.minibatch,
    )
    next_eval = (state["frames"] // settings.eval_every + 1) * settings.eval_every
    started = time.perf_counter() - state["seconds"]
    for data in collector:
        collected = time.perf_counter()
        with torch.no_grad():
            loss.value_estimator(
                data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        buffer.extend(data.reshape(-1))
        for _ in range(settings.epochs):
            for _ in range(settings.frames_per_batch // settings.minibatch):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), settings.max_grad_norm)
                optimiser.step()
        collector.update_policy_weights_()
        state["frames"] += data.numel()
        state["batches"] += 1
        state["seconds"] = time.perf_counter() - started
        episodes, successes, mean_return = batch_episodes(data)
        state["curve"].append(
            {
                "timesteps": state["frames"],
                "episodes": episodes,
                "selfplay_success": successes / episodes if episodes else float("nan"),
                "mean_return_per_car": mean_return,
                "entropy": float(terms["entropy"]),
                "update_seconds": time.perf_counter() - collected,
                "seconds": state["seconds"],
            }
        )
        write_csv("train.csv", state["curve"])
        print(
            f"{state['frames']:>8} env steps  {state['frames'] / state['seconds']:5.0f}/s  "
            f"self-play success {successes}/{episodes}  return/car {mean_return:6.2f}  "
            f"entropy {float(terms['entropy']):.3f}",
            flush=True,
        )
        if state["frames"] >= next_eval or state["frames"] >= settings.steps:
            evaluate_now()
            next_eval += settings.eval_every
        save_checkpoint()
        if state["frames"] >= settings.steps:
            break
    collector.shutdown()
    save_actor(out / "policy.pt", actor, config, made_with())
    print(f"wrote {out / 'policy.pt'} and {out / 'best_policy.pt'} ({state['seconds'] / 60:.1f} min)")


# --- evaluation ----------------------------------------------------------------------------------


def evaluate(model: Path, egos: list[str], episodes: int, out: Path, workers: int) -> None:
    """The model and each of ``egos`` as car_0 on encounters 0..episodes-1 against the mixed
    opponent (records in ``out``, resumable); prints and writes ``out/results.md``."""
    from agents.binomial import sign_test_p_value, wilson_interval
    from agents.experiments.encounters import run_encounters
    from agents.rl.selfplay_policy import load_actor
    from roundabout_env.config import coerce_config

    _, payload = load_actor(model)
    config = coerce_config(payload["config"])
    seeds = list(range(episodes))
    out.mkdir(parents=True, exist_ok=True)
    spec = f"selfplay:path={model}"
    names = {spec: f"selfplay ({model})", **{ego: ego for ego in egos}}
    records = {}
    for ego, label in names.items():
        file = out / f"encounters_{'selfplay' if ego == spec else ego}.jsonl"
        records[label] = run_encounters(ego, seeds, file, workers=workers, config=config)
    lines = [
        f"{episodes} encounters (seeds 0..{episodes - 1}), mixed opponents, n_cars = {config.n_cars}",
        "",
        "| ego (car_0) | encounters | success | 95 % Wilson | paired with the self-play policy |",
        "|---|---:|---:|---|---|",
    ]
    mine = {r["seed"]: r["outcome"] == "success" for r in records[names[spec]]}
    for label, rows in records.items():
        wins = sum(r["outcome"] == "success" for r in rows)
        low, high = wilson_interval(wins, len(rows))
        paired = ""
        if label != names[spec]:
            theirs = {r["seed"]: r["outcome"] == "success" for r in rows}
            only_theirs = sum(theirs[s] and not mine[s] for s in seeds)
            only_mine = sum(mine[s] and not theirs[s] for s in seeds)
            paired = (
                f"{label} wins {only_theirs}, self-play {only_mine} "
                f"(sign test p = {sign_test_p_value(only_theirs, only_mine):.2g})"
            )
        lines.append(f"| {label} | {len(rows)} | {wins / len(rows):.1%} | {low:.1%}–{high:.1%} | {paired} |")
    text = "\n".join(lines) + "\n"
    (out / "results.md").write_text(text)
    print(text)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    trainer = commands.add_parser(
        "train", help="self-play MAPPO/IPPO", formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    for field in fields(SelfPlaySettings):
        trainer.add_argument(
            f"--{field.name.replace('_', '-')}", type=type(field.default), default=field.default
        )
    trainer.add_argument("--out", type=Path, required=True, help="output folder")
    trainer.add_argument("--overwrite", action="store_true", help="start afresh in OUT")
    tester = commands.add_parser("evaluate", help="the trained policy on the paper's encounters, paired")
    tester.add_argument("--model", type=Path, required=True, help="a policy.pt / best_policy.pt of train")
    tester.add_argument("--episodes", type=int, default=1000, help="encounters (seeds 0..N-1)")
    tester.add_argument("--ego", default="adaptive,ppo", help="comma-separated egos to pair with")
    tester.add_argument("--workers", type=int, default=1, help="worker processes")
    tester.add_argument("--out", type=Path, required=True, help="output folder (records, results.md)")
    args = parser.parse_args()
    if args.command == "train":
        values = {field.name: getattr(args, field.name) for field in fields(SelfPlaySettings)}
        train(SelfPlaySettings(**values), args.out, args.overwrite)
    else:
        evaluate(
            args.model, [ego for ego in args.ego.split(",") if ego], args.episodes, args.out, args.workers
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
