"""``roundabout demo``: one seeded encounter, written as a video (or a PNG filmstrip)."""

from __future__ import annotations

import os
from pathlib import Path

from agents.cli import DefaultsHelpFormatter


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
    env = roundabout_env.parallel_env(render_mode="rgb_array")
    policies = {"car_0": make_policy(args.car0), "car_1": make_policy(args.car1)}
    result = run_episode(env, policies, seed=args.seed, scenario=args.scenario, record=True)
    env.close()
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
    if "car_0" in result.beliefs and result.beliefs["car_0"]:
        print(f"car_0 final belief P2 (opponent is type-2): {result.beliefs['car_0'][-1]:.2f}")
    print(f"wrote {len(result.frames)} frames to {out}")
    return 0
