"""``roundabout record``: run a seeded encounter, or continuous traffic, and write it as an
annotated video.

Every frame of an encounter shows the time, each car's policy and last action, a belief bar for
adaptive cars (P2, the probability that the other car is type-2) and, at the end, an outcome
banner held for ``--hold`` seconds. Several ``--car1`` policies record the same initial condition
against each of them, side by side (the paper's Fig. 3: the adaptive controller against a type-1
and a type-2 opponent)::

    roundabout record --car0 adaptive --car1 level2 --seed 0 --out rollout.mp4
    roundabout record --scenario fig3 --car0 adaptive --car1 level1 level2 --size 320 --out fig3.gif

With ``--traffic`` it records a run of continuous traffic instead (:mod:`roundabout_env.traffic`),
with the arrival options of ``roundabout traffic`` (:func:`agents.commands.traffic.add_arrival_arguments`;
one flow, a minute by default): one frame per step, each car in its driver's colour with its
vehicle number, the cars on the road and waiting, and each arm's queue
(:class:`roundabout_env.traffic_env.TrafficRendering`)::

    roundabout record --traffic --flow 300 --minutes 1 --mix gap-acceptance --out traffic.mp4

The frames are held in memory until the video is written: about 1 MB each at 600 × 600, four
per simulated second (about 260 MB a minute; ``--size`` makes them smaller).

mp4 and gif need the ``video`` extra (imageio, imageio-ffmpeg); without it a PNG filmstrip is
written instead.
"""

from __future__ import annotations

import argparse
import os

from agents.commands.traffic import ARRIVAL_DEFAULTS, add_arrival_arguments
from agents.help_format import DefaultsHelpFormatter

PANEL_GAP = 4  # white pixels between side-by-side recordings
#: The frame sizes ``--size`` allows [px]: a 4096 x 4096 frame takes 50 MB, and one frame per step
#: of a minute-long encounter is held in memory before the video is written.
SIZE_RANGE = (64, 4096)
#: The options of an encounter's recording and their defaults (destination: default).
ENCOUNTER_DEFAULTS = {"car0": "adaptive", "car1": ["level2"], "cars": 2, "scenario": "random"}
#: The arrival options of ``--traffic`` and their defaults here: a minute, not ten.
TRAFFIC_DEFAULTS = {**ARRIVAL_DEFAULTS, "minutes": 1.0}


def parse_size(text: str) -> tuple[int, int]:
    """ "600" -> (600, 600); "301x203" -> (301, 203) as (width, height), each in :data:`SIZE_RANGE`."""
    parts = text.lower().split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1:
        values *= 2
    low, high = SIZE_RANGE
    if len(values) != 2 or min(values) < low or max(values) > high:
        raise argparse.ArgumentTypeError(
            f"size must be N or WxH in pixels, each from {low} to {high}, got {text!r}"
        )
    return values[0], values[1]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "record",
        help="record an encounter, or continuous traffic (--traffic), as an annotated video (mp4/gif)",
        description="Run one seeded encounter and write it as a video annotated with the time, each car's "
        "policy and action, a belief bar for adaptive cars and an outcome banner. Several --car1 policies "
        "are recorded from the same initial condition side by side. With --traffic, record a run of "
        "continuous traffic instead (cars arriving at --flow veh/h on every arm, drivers from --mix, for "
        "--minutes), each car in its driver's colour, with the queues off the road. Writes .mp4/.gif with "
        "the 'video' extra installed, else a .png filmstrip.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--out", default="rollout.mp4", help="output file: .mp4, .gif or .png (filmstrip)")
    parser.add_argument("--car0", default=ENCOUNTER_DEFAULTS["car0"], help="policy name of car_0")
    parser.add_argument(
        "--car1",
        nargs="+",
        default=ENCOUNTER_DEFAULTS["car1"],
        help="policy name(s) of car_1; several are recorded side by side",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="reset seed of the encounter (with --traffic: the run's seed)"
    )
    parser.add_argument(
        "--cars",
        type=int,
        default=ENCOUNTER_DEFAULTS["cars"],
        help="cars N (1 to 8): car_1 .. car_{N-1} each drive the --car1 policy of the recording (its own "
        "policy and seed); an adaptive car_0 shows one belief bar per other car",
    )
    parser.add_argument(
        "--scenario", default=ENCOUNTER_DEFAULTS["scenario"], help="scenario name (random, fig3, ...)"
    )
    parser.add_argument(
        "--size", type=parse_size, default=(600, 600), help="frame size of one recording: N or WxH [px]"
    )
    parser.add_argument(
        "--fps", type=float, default=None, help="frames per second (default: the env's render_fps, real time)"
    )
    parser.add_argument(
        "--hold", type=float, default=1.0, help="seconds the last frame (with the outcome banner) is held"
    )
    traffic = parser.add_argument_group(
        "continuous traffic", "record a run of continuous traffic (the options of `roundabout traffic`)"
    )
    traffic.add_argument(
        "--traffic", action="store_true", help="record continuous traffic instead of an encounter"
    )
    add_arrival_arguments(traffic, "the flow per arm [veh/h] (one)", minutes=TRAFFIC_DEFAULTS["minutes"])
    parser.set_defaults(func=run)


def given_options(args, defaults: dict) -> list[str]:
    """The options of ``defaults`` (destination: default) that ``args`` sets otherwise."""
    return [
        "--" + dest.replace("_", "-") for dest, default in defaults.items() if getattr(args, dest) != default
    ]


def check_playback(fps: float, hold: float) -> None:
    """A ValueError unless ``fps`` (--fps) > 0 and ``hold`` (--hold) >= 0 seconds."""
    if not fps > 0:
        raise ValueError(f"fps (--fps) must be positive, got {fps!r}")
    if not hold >= 0:
        raise ValueError(f"hold (--hold) must be >= 0 seconds, got {hold!r}")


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
    from agents.errors import user_input
    from agents.experiments.runner import run_episode, start_encounter
    from agents.media.frames import episode_frames
    from agents.registry import make_policy

    with user_input():  # every argument is checked, and every policy made, before any encounter
        fps = float(roundabout_env.RoundaboutParallelEnv.metadata["render_fps"] if fps is None else fps)
        check_playback(fps, hold)
        env = roundabout_env.parallel_env(config={"n_cars": cars})
        lineups = []
        for opponent in car1:
            policies = {"car_0": make_policy(car0)}
            policies.update({agent: make_policy(opponent) for agent in env.possible_agents[1:]})
            start_encounter(env, policies, seed, scenario)
            lineups.append((opponent, policies))
    results, names, panels = [], [], []
    for opponent, policies in lineups:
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


def record_traffic(arrivals, seed: int, size=(600, 600), fps: float = 4.0, hold: float = 1.0, progress=True):
    """Run continuous traffic ``arrivals`` (an ArrivalConfig) from ``seed`` to its end, a frame
    after every step (:class:`roundabout_env.traffic_env.TrafficRendering`), the last one held for
    ``hold`` seconds at ``fps``; a progress bar over simulated seconds on stderr with ``progress``.

    Returns:
        (frames, sim): the uint8 (height, width, 3) frames (steps + round(hold·fps) of them) and
        the finished run (:class:`roundabout_env.traffic.TrafficSim`, its vehicles' records).
    """
    from agents.experiments.traffic_runs import drive
    from roundabout_env.traffic import TrafficSim
    from roundabout_env.traffic_env import TrafficRendering

    sim = TrafficSim(arrivals)
    rendering = TrafficRendering(sim, "rgb_array", size=size)
    frames = []
    drive(sim, seed, "recording traffic" if progress else None, lambda sim: frames.append(rendering.frame()))
    rendering.close()
    frames += [frames[-1]] * int(round(hold * fps))
    return frames, sim


def traffic_outcome(sim) -> str:
    """One line on a finished run: its vehicles and how their drives ended."""
    entered = [v for v in sim.vehicles if v.entered is not None]
    results = [v.result for v in entered]
    flow = "/".join(f"{f:g}" for f in sorted(set(sim.arrivals.flow)))
    return (
        f"traffic at {flow} veh/h per arm for {sim.time:g} s: {len(sim.vehicles)} arrived, {len(entered)} "
        f"entered, {results.count('objective')} reached their exits, {results.count('collision')} in "
        f"collisions, {results.count('off_road')} off the road, {results.count('deadlock')} removed as "
        f"stuck, {results.count('timeout')} still on the road at the end, {len(sim.vehicles) - len(entered)} "
        f"waiting; {sim.deadlock_events} deadlock events"
    )


def run(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import roundabout_env
    from agents.commands.traffic import parse_flows, run_arrivals
    from agents.errors import UsageError, user_input
    from agents.media.frames import video_backend_available
    from agents.outputs import output_file
    from roundabout_env.traffic_env import TrafficParallelEnv

    if args.traffic:
        misplaced = given_options(args, ENCOUNTER_DEFAULTS)
        if misplaced:
            raise UsageError(f"{', '.join(misplaced)}: for an encounter's recording, not with --traffic")
        flows = parse_flows(args.flow)
        if len(flows) != 1:
            raise UsageError(f"--flow {args.flow!r}: --traffic records one run; give one flow")
        arrivals = run_arrivals(args, flows)
    elif given_options(args, TRAFFIC_DEFAULTS):
        raise UsageError(
            f"{', '.join(given_options(args, TRAFFIC_DEFAULTS))}: for --traffic only; add --traffic"
        )
    with user_input():
        out = output_file(args.out, (".mp4", ".gif", ".png"))
    if out.suffix.lower() in (".mp4", ".gif") and not video_backend_available():
        out = out.with_suffix(".png")
        print(
            "imageio/imageio-ffmpeg not installed (pip install 'roundabout-env[video]'); writing a "
            f"filmstrip to {out}"
        )
    env_class = TrafficParallelEnv if args.traffic else roundabout_env.RoundaboutParallelEnv
    fps = float(env_class.metadata["render_fps"] if args.fps is None else args.fps)
    if args.traffic:
        with user_input():
            check_playback(fps, args.hold)
        frames, sim = record_traffic(arrivals, args.seed, size=args.size, fps=fps, hold=args.hold)
        print(traffic_outcome(sim))
        return write_frames(frames, out, fps)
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
    return write_frames(frames, out, fps)


def write_frames(frames, out, fps: float) -> int:
    """Write ``frames`` to ``out`` (:func:`agents.media.video.write_video`) and say so; 0."""
    from agents.media.video import write_video

    write_video(frames, out, fps=fps)
    size_kb = out.stat().st_size / 1024
    print(
        f"wrote {len(frames)} frames ({frames[0].shape[1]}x{frames[0].shape[0]}) to {out} ({size_kb:.0f} kB)"
    )
    return 0
