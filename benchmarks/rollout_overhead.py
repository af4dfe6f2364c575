"""How much of a MARL library's rollout is our env: the shared part of
``benchmarks/torchrl_overhead.py`` and ``benchmarks/rllib_overhead.py`` (not a script).

A rollout is run twice on the same env: once without a profiler, with our env's ``step`` and
``reset`` timed on the env object the library's wrapper calls (everything our env does, its
observations, infos and ``state()`` included), and once under cProfile (the cumulative times of
the same two methods). The rest is the library. cProfile adds a cost per Python call, more to a
wrapper's many small calls than to our compiled step, so its shares put more on the library than
the timed run does.
"""

from __future__ import annotations

import cProfile
import pstats
import time
from collections.abc import Callable


def timed_rollout(raw, rollout: Callable[[], object]) -> tuple[float, dict[str, float], object]:
    """(wall seconds, {"step": s, "reset": s} spent in ``raw``'s own methods, what ``rollout()``
    returned): ``rollout`` run once with ``raw.step`` and ``raw.reset`` timed on the instance."""
    spent = {"step": 0.0, "reset": 0.0}

    def timed(name):
        method = getattr(raw, name)

        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start

        return call

    raw.step, raw.reset = timed("step"), timed("reset")
    try:
        start = time.perf_counter()
        result = rollout()
        wall = time.perf_counter() - start
    finally:
        del raw.step, raw.reset  # the class's methods again
    return wall, spent, result


def profiled_rollout(rollout: Callable[[], object]) -> tuple[float, dict[str, float], pstats.Stats, object]:
    """(total seconds under cProfile, {"step": s, "reset": s} cumulative in
    ``roundabout_env/env.py``, the stats, what ``rollout()`` returned)."""
    profile = cProfile.Profile()
    profile.enable()
    result = rollout()
    profile.disable()
    stats = pstats.Stats(profile)
    ours = {"step": 0.0, "reset": 0.0}
    for (filename, _, name), (_, _, _, cumulative, _) in stats.stats.items():
        if filename.endswith("roundabout_env/env.py") and name in ours:
            ours[name] += cumulative
    return stats.total_tt, ours, stats, result


def print_table(library: str, steps: int, wall: float, spent: dict, profiled: float, ours: dict) -> None:
    """The markdown table of docs/marl.md: our step and reset, the library, the whole rollout."""
    print("| part | timed, s | share | cProfile, s | share |")
    print("|---|---:|---:|---:|---:|")
    rows = (
        ("RoundaboutParallelEnv.step", spent["step"], ours["step"]),
        ("RoundaboutParallelEnv.reset", spent["reset"], ours["reset"]),
        (library, wall - spent["step"] - spent["reset"], profiled - ours["step"] - ours["reset"]),
        ("whole rollout", wall, profiled),
    )
    for label, seconds, under_profile in rows:
        print(
            f"| {label} | {seconds:.2f} | {seconds / wall:.1%} | {under_profile:.2f} | "
            f"{under_profile / profiled:.1%} |"
        )
    print()
    print(f"{steps / wall:.0f} env steps/s without the profiler, {steps / profiled:.0f} under it")
