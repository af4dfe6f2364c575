"""``roundabout play``: drive one car with the keyboard against the controller, in a window.

As in the paper's human-operator experiment (section V-B: 70 runs by 7 operators), the
controller (default: the adaptive controller) drives car_0 and the person drives car_1; the
window shows the controller's live belief P2 that the person drives like a type-2 (aggressive)
driver. The game runs at real-time pace (``--fps``, default the env's 4 decisions per second, the
paper's Δt = 0.25 s). Keys: see :mod:`agents.drivers.keyboard`; Escape ends the session cleanly.

Each session is saved in its own folder under ``--out-dir`` (see :mod:`agents.media.sessions`);
``roundabout score-sessions DIR`` scores a set of them.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from agents.help_format import DefaultsHelpFormatter

CAPTION = "roundabout play - arrows drive, space brakes, Esc ends"


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "play",
        help="drive a car with the keyboard against the controller",
        description="Drive one car with the keyboard (arrow up/down: accelerate/decelerate, left/right: "
        "turn, "
        "space: hard brake, no key: maintain, Esc: end) against a controller in a window, in real time; the "
        "controller's live belief about you is shown. Every session is saved (session.json and a video) in "
        "its own "
        "folder under --out-dir; score a set with `roundabout score-sessions DIR`.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument(
        "--opponent", default="adaptive", help="policy name of the controller you play against"
    )
    parser.add_argument(
        "--car",
        default="car_1",
        choices=["car_0", "car_1"],
        help="the car you drive (the paper's operators drove the opponent, car_1)",
    )
    parser.add_argument(
        "--scenario", default="random", help="scenario name (random: a seeded random encounter)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="reset seed of the first round (default: from the clock; saved with the session)",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="sessions to play one after another (seeds seed, seed+1, ...); Esc stops them all",
    )
    parser.add_argument(
        "--fps",
        type=float,
        default=None,
        help="decisions per second (default: the env's render_fps, 4, i.e. real time at dt = 0.25 s)",
    )
    parser.add_argument(
        "--out-dir", default="sessions", help="folder that receives one sub-folder per session"
    )
    parser.add_argument(
        "--countdown", type=float, default=3.0, help="seconds the start is shown before the cars move"
    )
    parser.add_argument("--linger", type=float, default=2.0, help="seconds the outcome is shown at the end")
    parser.add_argument("--size", type=int, default=600, help="window width and height [px]")
    parser.add_argument("--no-video", action="store_true", help="save only session.json")
    parser.set_defaults(func=run)


def play_session(
    env,
    policies: dict,
    human_agent: str,
    seed: int | None,
    scenario,
    renderer,
    fps: float,
    countdown: float = 0.0,
    linger: float = 0.0,
    names: dict | None = None,
):
    """Play one encounter in the window at ``fps`` decisions per second.

    Args:
        env: a ``roundabout_env.parallel_env()`` (no render mode: ``renderer`` draws).
        policies: agent -> policy; ``policies[human_agent]`` is the keyboard driver (anything with
            ``quit_requested`` and ``poll()`` is polled between decisions).
        human_agent: the car the person drives.
        seed, scenario: as for :func:`agents.run_episode`.
        renderer: a RoundaboutRenderer in "human" mode; each frame ticks its clock at ``fps``.
        countdown, linger: seconds shown before the start and after the end [s].
        names: agent -> name on its label.

    Returns:
        The EpisodeResult; its outcome is "quit" if the person pressed Escape before the end.
    """
    from agents.experiments.runner import run_episode
    from agents.media.episode_file import QUIT
    from agents.media.frames import frame_annotations, outcome_text
    from roundabout_env import AGENTS

    human = policies[human_agent]
    names = (
        {agent: getattr(policy, "name", agent) for agent, policy in policies.items()}
        if names is None
        else names
    )
    shown = {agent: (f"{names[agent]} (you)" if agent == human_agent else names[agent]) for agent in AGENTS}
    dt = env.config.dt

    def draw(result, banner=None):
        k = result.steps
        labels, beliefs = frame_annotations(result, shown, k)
        renderer.draw(
            result.trajectory[k], result.active[k], k * dt, labels=labels, beliefs=beliefs, banner=banner
        )

    def poll() -> bool:
        if hasattr(human, "poll"):
            human.poll()
        return bool(getattr(human, "quit_requested", False))

    started = []

    def on_step(snapshot) -> bool:
        # Called after the reset and after every step: show it (waiting out the rest of 1/fps),
        # then read Escape between two steps, so a step is taken whole or not at all.
        result = snapshot()
        draw(result)
        if not started:
            started.append(True)
            _set_caption()
            frames = int(round(countdown * fps))
            for k in range(frames):
                draw(result, banner=f"starting in {math.ceil((frames - k) / fps)} s")
                if poll():
                    return True
        return poll()

    result = run_episode(env, policies, seed, scenario=scenario, on_step=on_step)
    if result.stopped:
        result.outcome = QUIT
    text = outcome_text(result, dt)
    for _ in range(max(1, int(round(linger * fps)))):
        draw(result, banner=text)
        if linger <= 0:
            break
    return result


def _set_caption() -> None:
    import pygame

    if pygame.display.get_init():
        pygame.display.set_caption(CAPTION)


def play(
    opponent: str = "adaptive",
    human_agent: str = "car_1",
    scenario="random",
    seed: int | None = None,
    rounds: int = 1,
    fps: float | None = None,
    out_dir="sessions",
    countdown: float = 3.0,
    linger: float = 2.0,
    size: int = 600,
    video: bool = True,
    keyboard=None,
    log=print,
) -> list[Path]:
    """Play ``rounds`` sessions and save each; return their folders. ``keyboard`` replaces the
    :class:`~agents.drivers.keyboard.KeyboardPolicy` (for tests, or another input device)."""
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import roundabout_env
    from agents.drivers.keyboard import CONTROLS_HELP, KeyboardPolicy
    from agents.media.episode_file import QUIT
    from agents.media.sessions import new_session_folder, save_session
    from agents.registry import make_policy
    from roundabout_env import AGENTS
    from roundabout_env.rendering import RoundaboutRenderer

    if human_agent not in AGENTS:
        raise ValueError(f"human_agent must be one of {list(AGENTS)}, got {human_agent!r}")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"rounds must be an int >= 1, got {rounds!r}")
    env = roundabout_env.parallel_env()
    fps = float(env.metadata["render_fps"] if fps is None else fps)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    controller_agent = next(agent for agent in AGENTS if agent != human_agent)
    keyboard = KeyboardPolicy() if keyboard is None else keyboard
    if seed is None:
        seed = int(time.time()) % 100_000
    renderer = RoundaboutRenderer(env.model, mode="human", fps=fps, size=(size, size))
    log(f"you drive {human_agent} against {opponent} ({controller_agent}); {CONTROLS_HELP}")
    folders = []
    try:
        for round_index in range(rounds):
            round_seed = seed + round_index
            policies = {human_agent: keyboard, controller_agent: make_policy(opponent)}
            names = {human_agent: getattr(keyboard, "name", "keyboard"), controller_agent: opponent}
            renderer.reset()
            result = play_session(
                env, policies, human_agent, round_seed, scenario, renderer, fps, countdown, linger, names
            )
            folder = new_session_folder(out_dir, round_seed)
            paths = save_session(
                folder, result, env.config, names, human_agent, scenario, fps, video=video, size=(size, size)
            )
            folders.append(folder)
            beliefs = result.beliefs.get(controller_agent)
            belief = (
                f"; {opponent}'s final belief P2 that you are type-2: {beliefs[-1]:.2f}" if beliefs else ""
            )
            log(
                f"round {round_index + 1}/{rounds} (seed {round_seed}): {result.outcome} after "
                f"{result.steps * env.config.dt:.2f} s{belief}"
            )
            log(f"saved {paths['json']}" + (f" and {paths['video']}" if paths["video"] else ""))
            if result.outcome == QUIT:
                break
    finally:
        renderer.close()
        env.close()
    return folders


def run(args) -> int:
    import pygame

    try:
        folders = play(
            opponent=args.opponent,
            human_agent=args.car,
            scenario=args.scenario,
            seed=args.seed,
            rounds=args.rounds,
            fps=args.fps,
            out_dir=args.out_dir,
            countdown=args.countdown,
            linger=args.linger,
            size=args.size,
            video=not args.no_video,
        )
    except pygame.error as error:
        print(
            f"could not open the game window ({error}); play needs a display (SDL_VIDEODRIVER=dummy runs it "
            "headless, without keys)"
        )
        return 1
    print(
        f"{len(folders)} session(s) in {args.out_dir}; score them with: roundabout score-sessions "
        f"{args.out_dir}"
    )
    return 0
