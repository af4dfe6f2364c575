"""``roundabout demo``: one seeded encounter, written as a video (or a PNG filmstrip)."""

from __future__ import annotations

import os
from pathlib import Path

from agents.help_format import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run one seeded encounter and write it as a video",
        description="Run one seeded encounter (default: the adaptive controller as car_0 against the paper's "
        "random-type level-k opponent), write the frames and print the outcome. Writes .mp4/.gif with the "
        "'video' extra installed, else a .png filmstrip.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--out", default="demo.mp4", help="output file: .mp4, .gif or .png (filmstrip)")
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the encounter")
    parser.add_argument("--car0", default="adaptive", help="policy name of car_0")
    parser.add_argument("--car1", default="mixed", help="policy name of car_1")
    parser.add_argument("--scenario", default="random", help="scenario name")
    parser.add_argument(
        "--cars",
        type=int,
        default=2,
        help="cars N (1 to 8): car_1 .. car_{N-1} each drive --car1 (its own policy and seed); an adaptive "
        "car_0 shows one belief bar per other car",
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.media.video import write_video
    from agents.registry import make_policy

    out = Path(args.out)
    if out.suffix.lower() in (".mp4", ".gif"):
        try:
            import imageio  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            out = out.with_suffix(".png")
            print(
                "imageio/imageio-ffmpeg not installed (pip install 'roundabout-env[video]'); writing a "
                f"filmstrip to {out}"
            )
    from agents.media.frames import episode_frames

    env = roundabout_env.parallel_env(render_mode="rgb_array", config={"n_cars": args.cars})
    policies = {"car_0": make_policy(args.car0)}
    policies.update({agent: make_policy(args.car1) for agent in env.possible_agents[1:]})
    result = run_episode(env, policies, seed=args.seed, scenario=args.scenario, record=args.cars == 2)
    env.close()
    if args.cars != 2:  # drawn again from the trajectory, with one belief bar per other car
        names = {agent: getattr(policy, "name", agent) for agent, policy in policies.items()}
        result.frames = episode_frames(result, env.config, names)
    write_video(result.frames, out, fps=env.metadata["render_fps"])
    opponent_type = getattr(policies["car_1"], "k", None)
    print(
        f"car_0: {args.car0}, car_1: {args.car1}"
        + (f" (level-{opponent_type})" if opponent_type is not None and args.car1 == "mixed" else "")
    )
    print(
        f"outcome: {result.outcome} after {result.steps} steps ({result.steps * env.config.dt:.2f} s); "
        f"results {result.results}"
    )
    per_car = result.car_beliefs.get("car_0") or {}
    if args.cars != 2 and per_car:
        shown = ", ".join(f"{other} {values[-1]:.2f}" for other, values in per_car.items() if values)
        print(f"car_0 final beliefs P2 (that car is type-2): {shown}")
    elif "car_0" in result.beliefs and result.beliefs["car_0"]:
        print(f"car_0 final belief P2 (opponent is type-2): {result.beliefs['car_0'][-1]:.2f}")
    print(f"wrote {len(result.frames)} frames to {out}")
    return 0
