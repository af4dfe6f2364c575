"""The paper's Fig. 6 (d) without a human: the adaptive ego against a driver that switches type.

In the paper's second experiment (section V-B) one human operator first accelerates to pass
first, so the controller believes him type-2 and yields; then, too close to the ego car, he backs
off, and the belief falls to type-1 and the ego goes first (Fig. 6 (d), Fig. 7 (b)). Here the
operator is :class:`agents.drivers.switching.SwitchingPolicy` with ``when="close"`` (type-2 until
the two cars' s-zones first overlap, type-1 from then on), from one initial condition
(:data:`FIG6_OPTIONS`, hand-placed cars for ``reset(options=...)``), found by
``python -m agents.experiments.fig6 --search`` among the seeded random encounters: the first whose episode
shows the paper's story (the switch happens, P2 rises above 0.5 before it and falls below 0.5
after it, and both cars succeed). ``tests/test_opponents.py`` holds the scenario to that story.

``python -m agents.experiments.fig6 --out-dir docs`` writes ``fig6_beliefs.png`` (the belief histories
against a type-2 driver and against the switching driver from the same start, beside the
paper's Fig. 7 (a) and (b)) and ``fig6_filmstrip.png``; ``roundabout reproduce`` writes the same
into its output folder.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: The Fig. 6 start (found by ``python -m agents.experiments.fig6 --search``; see the module docstring).
FIG6_OPTIONS = {
    "initial_state": [[37.018, 2.0, -3.142, 0.075], [2.0, -25.116, 1.571, 1.869]],
    "routes": [[0, 2], [3, 2]],
}
#: Where the start came from: the random encounter of this seed, its poses rounded to 1 mm / 0.001 rad.
FIG6_SOURCE_SEED = 50
#: The opponent of Fig. 6 (d).
FIG6_OPPONENT = "switching"
#: Filmstrip times [s].
FIG6_TIMES = (4.0, 5.5, 7.0, 8.0, 9.5)


def fig6_story(result, opponent) -> dict | None:
    """The facts of the paper's story in an episode of the adaptive car_0 against a switching
    car_1, or None if the episode does not tell it: {"switch_step", "peak_before", "low_after"}."""
    beliefs = result.beliefs.get("car_0") or []
    step = getattr(opponent, "switch_step", None)
    if step is None or result.outcome != "success" or step >= len(beliefs):
        return None
    before, after = beliefs[: step + 1], beliefs[step + 1 :]
    if not after or max(before) <= 0.5 or min(after) >= 0.5:
        return None
    return {"switch_step": step, "peak_before": max(before), "low_after": min(after)}


def play(options, opponent: str = FIG6_OPPONENT, env=None):
    """(result, opponent policy) of the adaptive ego against ``opponent`` from reset ``options``."""
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = env or roundabout_env.parallel_env()
    driver = make_policy(opponent)
    result = run_episode(env, {"car_0": make_policy("adaptive"), "car_1": driver}, seed=0, scenario=options)
    return result, driver


def search(seeds, config=None) -> tuple[int, dict] | None:
    """The first seed whose random encounter, placed by hand with its poses rounded, tells the
    story (:func:`fig6_story`) against the switching driver and succeeds against a type-2 one;
    (seed, reset options), or None."""
    import roundabout_env

    env = roundabout_env.parallel_env(config=config)
    for seed in seeds:
        _, infos = env.reset(seed=seed)
        info = infos["car_0"]
        options = {
            "initial_state": [[round(float(v), 3) for v in pose] for pose in env.state_array],
            "routes": [[int(info["entry_arm"][k]), int(info["exit_arm"][k])] for k in (0, 1)],
        }
        result, driver = play(options, env=env)
        if fig6_story(result, driver) is None:
            continue
        if play(options, "level2", env=env)[0].outcome == "success":
            return seed, options
    return None


def run_fig6(out, options=None) -> dict:
    """Play Fig. 6 against a type-2 and the switching driver; write the belief histories (JSON and
    ``fig6_beliefs.png``) and ``fig6_filmstrip.png`` into ``out``; return what was printed."""
    import roundabout_env
    from agents.media.plots import plot_beliefs, plot_filmstrip

    options = options or FIG6_OPTIONS
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = roundabout_env.parallel_env()
    dt = env.config.dt
    type2, _ = play(options, "level2", env=env)
    switching, driver = play(options, env=env)
    story = fig6_story(switching, driver)
    lines = []
    for label, result in (("type-2", type2), ("switching", switching)):
        finish = result.finish_step
        lines.append(
            f"fig6 vs {label}: outcome {result.outcome}; ego reaches its objective at step "
            f"{finish['car_0']}, "
            f"opponent at step {finish['car_1']}; final P2 = {result.beliefs['car_0'][-1]:.2f}"
        )
    if story:
        lines.append(
            f"fig6 switching: type-2 -> type-1 at t = {story['switch_step'] * dt:.2f} s (s-zones overlap); "
            f"P2 peaks at {story['peak_before']:.2f} before, falls to {story['low_after']:.2f} after"
        )
    else:
        lines.append("fig6 switching: the episode does not show the switch story")
    for line in lines:
        print(line)
    switch_text = f" at t = {story['switch_step'] * dt:.2f} s" if story else ""
    rows = ["(a) vs type-2 (level2)", f"(b) vs switching: type-2, type-1{switch_text}"]
    (out / "fig6_beliefs.json").write_text(
        json.dumps({rows[0]: type2.beliefs["car_0"], rows[1]: switching.beliefs["car_0"]})
    )
    beliefs = plot_beliefs(
        [type2, switching],
        out / "fig6_beliefs.png",
        labels=rows,
        dt=dt,
        title="controller's belief P2(t), Fig. 6",
    )
    strip = plot_filmstrip(
        [type2, switching],
        out / "fig6_filmstrip.png",
        times=FIG6_TIMES,
        names=[{"car_0": "adaptive", "car_1": "level2"}, {"car_0": "adaptive", "car_1": "switching"}],
        row_labels=["(c)", "(d)"],
        title="adaptive controller (blue) vs a type-2 driver (c) and a driver that switches to type-1 (d)",
    )
    print(f"wrote {beliefs} and {strip}")
    return {"lines": lines, "story": story}


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    parser = argparse.ArgumentParser(
        prog="python -m agents.experiments.fig6",
        description="The paper's Fig. 6 (d) with a switching driver: write fig6_beliefs.png and "
        "fig6_filmstrip.png, or search the seeded encounters for the start (--search).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--out-dir", default="docs", help="folder for fig6_beliefs.png and fig6_filmstrip.png"
    )
    parser.add_argument("--search", type=int, default=0, metavar="N", help="search seeds 0..N-1 for a start")
    args = parser.parse_args(argv)
    if args.search:
        found = search(range(args.search))
        if found is None:
            print(f"no start among seeds 0..{args.search - 1} tells the story")
            return 1
        seed, options = found
        print(f"seed {seed}: FIG6_OPTIONS = {options!r}")
        return 0
    run_fig6(args.out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
