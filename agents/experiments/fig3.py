"""The paper's Fig. 3 and Fig. 4: the adaptive controller against a type-1 and a type-2 opponent
from one initial condition (the ``fig3`` scenario), drawn as a filmstrip at the paper's times
(:data:`agents.media.plots.FIG3_TIMES`) and as the controller's belief histories P2(t).

``python -m agents.experiments.fig3 --out-dir docs`` writes ``fig3_filmstrip.png`` and
``fig4_beliefs.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def fig3_episodes(opponents=("level1", "level2"), scenario: str = "fig3", seed: int = 0):
    """The adaptive controller (car_0) against each opponent from the named scenario; returns
    (results, names)."""
    import roundabout_env
    from agents.experiments.runner import run_episode
    from agents.registry import make_policy

    env = roundabout_env.parallel_env()
    results, names = [], []
    for opponent in opponents:
        results.append(
            run_episode(
                env,
                {"car_0": make_policy("adaptive"), "car_1": make_policy(opponent)},
                seed=seed,
                scenario=scenario,
            )
        )
        names.append({"car_0": "adaptive", "car_1": opponent})
    env.close()
    return results, names


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import roundabout_env
    from agents.media.plots import FIG3_TIMES, plot_beliefs, plot_filmstrip

    parser = argparse.ArgumentParser(
        prog="python -m agents.experiments.fig3",
        description="Run the adaptive controller against a type-1 and a type-2 opponent from one initial "
        "condition and "
        "write the paper's Fig. 3 (filmstrip) and Fig. 4 (belief histories) as PNG.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--out-dir", default="docs", help="folder for fig3_filmstrip.png and fig4_beliefs.png"
    )
    parser.add_argument("--scenario", default="fig3", help="scenario name")
    parser.add_argument("--seed", type=int, default=0, help="reset seed")
    parser.add_argument(
        "--times", type=float, nargs="+", default=list(FIG3_TIMES), help="filmstrip times [s]"
    )
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results, names = fig3_episodes(scenario=args.scenario, seed=args.seed)
    rows = ["(a) vs type-1 (level1)", "(b) vs type-2 (level2)"]
    dt = roundabout_env.RoundaboutConfig().dt
    for result, row in zip(results, rows):
        print(
            f"{row}: {result.outcome} after {result.steps * dt:.2f} s; final P2 "
            f"{result.beliefs['car_0'][-1]:.2f}"
        )
    strip = plot_filmstrip(
        results,
        out / "fig3_filmstrip.png",
        times=args.times,
        names=names,
        row_labels=["(a)", "(b)"],
        title=f"adaptive controller (blue) vs type-1 (a) and type-2 (b), scenario {args.scenario!r}",
    )
    beliefs = plot_beliefs(results, out / "fig4_beliefs.png", labels=rows, title="controller's belief P2(t)")
    print(f"wrote {strip} and {beliefs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
