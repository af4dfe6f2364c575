"""Binomial statistics of success counts: the Wilson interval of a success rate and the exact sign
test of a paired comparison. Used by the experiments' tables and the training-curve plot, so it sits
below both (docs/design.md section 3)."""

from __future__ import annotations

import math


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z**2 / trials
    centre = (p + z**2 / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def sign_test_p_value(wins: int, losses: int) -> float:
    """Exact two-sided binomial (sign) test of ``wins`` against ``losses`` under p = 1/2: the
    probability of a split at least as uneven; 1.0 with no discordant pairs."""
    trials = wins + losses
    if trials == 0:
        return 1.0
    tail = sum(math.comb(trials, i) for i in range(min(wins, losses) + 1)) / 2.0**trials
    return min(1.0, 2.0 * tail)
