"""``roundabout record``: run a seeded encounter and write it as an annotated video.

Every frame shows the time, each car's policy and last action, a belief bar for adaptive cars
(P2, the probability that the other car is type-2) and, at the end, an outcome banner held for
``--hold`` seconds. Several ``--car1`` policies record the same initial condition against each of
them, side by side (the paper's Fig. 3: the adaptive controller against a type-1 and a type-2
opponent)::

    roundabout record --car0 adaptive --car1 level2 --seed 0 --out rollout.mp4
    roundabout record --scenario fig3 --car0 adaptive --car1 level1 level2 --size 320 --out fig3.gif

mp4 and gif need the ``video`` extra (imageio, imageio-ffmpeg); without it a PNG filmstrip is
written instead.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from agents.help_format import DefaultsHelpFormatter

PANEL_GAP = 4  # white pixels between side-by-side recordings


def parse_size(text: str) -> tuple[int, int]:
    """ "600" -> (600, 600); "301x203" -> (301, 203) as (width, height)."""
    parts = text.lower().split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1:
        values *= 2
    if len(values) != 2 or min(values) < 64:
        raise argparse.ArgumentTypeError(f"size must be N or WxH in pixels, each at least 64, got {text!r}")
    return values[0], values[1]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "record",
        help="record an encounter as an annotated video (mp4/gif)",
        description="Run one seeded encounter and write it as a video annotated with the time, each car's "
        "policy "
        "and action, a belief bar for adaptive cars and an outcome banner. Several --car1 policies are "
        "recorded "
        "from the same initial condition side by side. Writes .mp4/.gif with the 'video' extra installed, "
        "else a "
        ".png filmstrip.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--out", default="rollout.mp4", help="output file: .mp4, .gif or .png (filmstrip)")
    parser.add_argument("--car0", default="adaptive", help="policy name of car_0")
    parser.add_argument(
        "--car1",
        nargs="+",
        default=["level2"],
        help="policy name(s) of car_1; several are recorded side by side",
    )
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the encounter")
    parser.add_argument(
        "--cars",
        type=int,
        default=2,
        help="cars N (1 to 8): car_1 .. car_{N-1} each drive the --car1 policy of the recording (its own "
        "policy and seed); an adaptive car_0 shows one belief bar per other car",
    )
    parser.add_argument("--scenario", default="random", help="scenario name (random, fig3, ...)")
    parser.add_argument(
        "--size", type=parse_size, default=(600, 600), help="frame size of one recording: N or WxH [px]"
    )
    parser.add_argument(
        "--fps", type=float, default=None, help="frames per second (default: the env's render_fps, real time)"
    )
    parser.add_argument(
        "--hold", type=float, default=1.0, help="seconds the last frame (with the outcome banner) is held"
    )
    parser.set_defaults(func=run)


def describe(policy, name: str) -> str:
    """The label of a policy: its name, and the drawn type of the "mixed" opponent."""
    k = getattr(policy, "k", None)
    return f"{name} (level{k})" if name == "mixed" and k is not None else name


def record(
    car0: str,
    car1: list,
    seed: int,
    scenario: str,
    size=(600, 600),
    fps: float | None = None,
    hold: float = 1.0,
    cars: int = 2,
):
    """Run ``car0`` against each of ``car1`` from one initial condition (with ``cars`` > 2, every
    other car drives that ``car1`` policy, each its own instance).

    Returns:
        (frames, results, names): the annotated frames (recordings side by side, each held on its
        last frame until the longest ends, then for ``hold`` seconds), the EpisodeResults and the
        label names per recording.
    """
    import numpy as np

    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.media.frames import episode_frames
    from agents.registry import make_policy

    fps = float(roundabout_env.RoundaboutParallelEnv.metadata["render_fps"] if fps is None else fps)
    if not fps > 0:
        raise ValueError(f"fps (--fps) must be positive, got {fps!r}")
    if not hold >= 0:
        raise ValueError(f"hold (--hold) must be >= 0 seconds, got {hold!r}")
    env = roundabout_env.parallel_env(config={"n_cars": cars})
    results, names, panels = [], [], []
    for opponent in car1:
        policies = {"car_0": make_policy(car0)}
        policies.update({agent: make_policy(opponent) for agent in env.possible_agents[1:]})
        result = run_episode(env, policies, seed=seed, scenario=scenario)
        label = {"car_0": describe(policies["car_0"], car0)}
        label.update({agent: describe(policies[agent], opponent) for agent in env.possible_agents[1:]})
        results.append(result)
        names.append(label)
        panels.append(episode_frames(result, env.config, label, size=size, hold=0))
    env.close()
    length = max(len(p) for p in panels) + int(round(hold * fps))
    panels = [p + [p[-1]] * (length - len(p)) for p in panels]
    if len(panels) == 1:
        frames = panels[0]
    else:
        height = panels[0][0].shape[0]
        gap = np.full((height, PANEL_GAP, 3), 255, dtype=np.uint8)
        frames = []
        for k in range(length):
            row = [panels[0][k]]
            for panel in panels[1:]:
                row += [gap, panel[k]]
            frames.append(np.ascontiguousarray(np.concatenate(row, axis=1)))
    return frames, results, names


def run(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import roundabout_env
    from agents.media.frames import video_backend_available
    from agents.media.video import write_video

    out = Path(args.out)
    if out.suffix.lower() in (".mp4", ".gif") and not video_backend_available():
        out = out.with_suffix(".png")
        print(
            "imageio/imageio-ffmpeg not installed (pip install 'roundabout-env[video]'); writing a "
            f"filmstrip to {out}"
        )
    fps = float(roundabout_env.RoundaboutParallelEnv.metadata["render_fps"] if args.fps is None else args.fps)
    frames, results, names = record(
        args.car0,
        args.car1,
        args.seed,
        args.scenario,
        size=args.size,
        fps=fps,
        hold=args.hold,
        cars=args.cars,
    )
    dt = roundabout_env.RoundaboutConfig().dt
    for result, label in zip(results, names):
        line = (
            f"car_0 {label['car_0']} vs car_1 {label.get('car_1', '-')}: {result.outcome} after "
            f"{result.steps} steps ({result.steps * dt:.2f} s)"
        )
        for agent, values in result.beliefs.items():
            per_car = result.car_beliefs.get(agent) or {}
            if args.cars > 2 and per_car:
                line += f"; {agent} final P2 " + ", ".join(
                    f"{other} {history[-1]:.2f}" for other, history in per_car.items() if history
                )
            elif values:
                line += f"; {agent} final P2 {values[-1]:.2f}"
        print(line)
    write_video(frames, out, fps=fps)
    size_kb = out.stat().st_size / 1024
    print(
        f"wrote {len(frames)} frames ({frames[0].shape[1]}x{frames[0].shape[0]}) to {out} ({size_kb:.0f} kB)"
    )
    return 0
