"""What a reset seed fixes: the one rule behind every seeded encounter.

Encounter seed ``s`` (a non-negative int) fixes the scenario and every policy's seed:

* the scenario (poses, routes): the parallel env draws it from
  ``gymnasium.utils.seeding.np_random(s)``'s generator (set to its state,
  :func:`roundabout_env.pcg64.seeded_state`), so ``scenario == s``;
* the policies: car_0's and car_1's policies are reset with the two words of
  ``numpy.random.SeedSequence(s).generate_state(2)``, in the order of ``roundabout_env.AGENTS``;
  with N cars (``RoundaboutConfig.n_cars``) car_k's policy gets word k of
  ``generate_state(N)``. The words are a prefix-stable stream, so car_0's and car_1's seeds are
  the same for every N >= 2 (and car_0's for N = 1).

:func:`encounter_seeds` is that rule. The parallel env, the Gymnasium view (whose opponent is
car_1), :func:`agents.run_episode` and everything built on it (``roundabout reproduce``,
``roundabout tournament``, ``train-rl``'s evaluation) follow it, so seed ``s`` is the same
encounter in all of them.

Why this rule: it is what the parallel env and ``run_episode`` already did before the rule was
written down (the env took the reset seed for its scenario, the runner derived the policies'
seeds with ``SeedSequence``), so the encounters of ``reproduce`` and ``tournament`` stayed as they
were, and only the Gymnasium view, which drew its scenario and opponent seeds from its own
generator, changed. The scenario uses ``s`` itself and the policies use ``SeedSequence`` words
derived from it, so no policy's stream is the scenario's stream.

An unseeded reset: the parallel env continues its generator; the Gymnasium view draws the next
encounter seed from its ``np_random`` (a seeded reset reseeds it) and plays that encounter, so a
run of unseeded resets is reproducible from the first seed and each encounter can be replayed by
its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .names import DEFAULT_CARS, check_encounter_cars


@dataclass(frozen=True)
class EncounterSeeds:
    """The seeds of one encounter.

    Attributes:
        scenario: the seed of the parallel env's scenario generator (poses, routes), or None.
        policies: the reset seed of each car's policy (car_0 first), or Nones.
    """

    scenario: int | None
    policies: tuple[int | None, ...]


def scenario_seed(seed: int | None) -> int | None:
    """The seed of encounter ``seed``'s scenario generator: the encounter seed itself, checked
    (a ValueError unless it is a non-negative int or None); :func:`encounter_seeds` without the
    policies' seeds, for the env's reset."""
    if seed is not None and not (isinstance(seed, int) and seed >= 0):
        raise ValueError(
            f"an encounter seed must be a non-negative int or None, got {seed!r} of type "
            f"{type(seed).__name__}"
        )
    return seed


def encounter_seeds(seed: int | None, n_cars: int = DEFAULT_CARS) -> EncounterSeeds:
    """The scenario seed and the ``n_cars`` policies' seeds of encounter ``seed`` (None: all unseeded)."""
    check_encounter_cars(n_cars)
    scenario_seed(seed)
    if seed is None:
        return EncounterSeeds(scenario=None, policies=(None,) * n_cars)
    policies = tuple(int(word) for word in np.random.SeedSequence(seed).generate_state(n_cars))
    return EncounterSeeds(scenario=seed, policies=policies)
