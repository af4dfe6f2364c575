"""Agent names, in their own small module so that the env, the renderer and the seed rule share
them without importing each other.

Car ``k`` of an N-car encounter is ``"car_k"``, k = 0 .. N − 1; car_0 is the ego of the Gymnasium
view. ``AGENTS`` is the default two-car game's pair ``("car_0", "car_1")``.
"""

from __future__ import annotations

#: The fewest and the most cars on the road at once (``RoundaboutConfig.n_cars``): the rows of the
#: traffic arrays. An encounter (the parallel env, the Gymnasium and vector views) has at most
#: MAX_ENCOUNTER_CARS of them; continuous traffic (:mod:`roundabout_env.traffic`) up to MAX_CARS.
MIN_CARS, MAX_CARS = 1, 32
#: The most cars of one encounter: the scenarios place up to two per arm.
MAX_ENCOUNTER_CARS = 8
#: The number of cars of the paper's game, the default.
DEFAULT_CARS = 2


def agent_names(n_cars: int) -> tuple[str, ...]:
    """``("car_0", ..., "car_{n_cars-1}")``; a ValueError unless ``n_cars`` is an int in
    [MIN_CARS, MAX_CARS]."""
    if isinstance(n_cars, bool) or not isinstance(n_cars, int) or not MIN_CARS <= n_cars <= MAX_CARS:
        raise ValueError(f"n_cars must be an int in [{MIN_CARS}, {MAX_CARS}], got {n_cars!r}")
    return tuple(f"car_{k}" for k in range(n_cars))


def check_encounter_cars(n_cars: int) -> int:
    """``n_cars`` if an encounter can have that many cars (1 to MAX_ENCOUNTER_CARS), else a
    ValueError naming the range and where more cars drive (continuous traffic)."""
    agent_names(n_cars)
    if n_cars > MAX_ENCOUNTER_CARS:
        raise ValueError(
            f"n_cars = {n_cars}: an encounter has n_cars in [{MIN_CARS}, {MAX_ENCOUNTER_CARS}] (two cars per "
            "arm at most); more cars drive in continuous traffic (roundabout_env.traffic_env)"
        )
    return n_cars


AGENTS = agent_names(DEFAULT_CARS)
