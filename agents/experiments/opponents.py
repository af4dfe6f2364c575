"""Opponents by spec, for ``roundabout reproduce --opponent`` and ``roundabout tournament``.

A spec is a policy name known to :func:`agents.make_policy`, optionally followed by its
parameters as ``:key=value`` pairs (:mod:`agents.policy_specs`): ``quantal:k=2:temperature=1``,
``noisy:epsilon=0.1``, ``switching:at=2.5``, ``gap-acceptance:critical_gap=3``.

The **canonical spec** of a policy (:func:`canonical_spec`) is its name and every parameter it
resolved, defaults included, sorted (``quantal:k=1:temperature=1.0``): the results of an
opponent are stored under it, so results of other parameters, or of changed defaults, are never
mixed. The paper's test opponent ``mixed`` (no parameters) is just ``mixed``.
"""

from __future__ import annotations

import re

from agents.policy_specs import parse_spec
from agents.registry import make_policy


def canonical_spec(spec: str) -> str:
    """The spec with every parameter the policy resolved, sorted; the name alone for a policy
    without parameters (``mixed``)."""
    name, _ = parse_spec(spec)
    params = getattr(make_policy(spec), "params", None)
    if not params:
        return spec.strip()
    return ":".join([name] + [f"{key}={value}" for key, value in sorted(params.items()) if value is not None])


def spec_slug(spec: str) -> str:
    """A file-name-safe form of a canonical spec: ``quantal:k=1:temperature=1.0`` ->
    ``quantal_k1_temperature1.0``."""
    return re.sub(r"[^A-Za-z0-9._-]", "", canonical_spec(spec).replace(":", "_"))


def parse_opponents(text: str, config=None) -> list[str]:
    """The canonical specs of a comma-separated list, each built once (so a bad one fails before
    any work; with a RoundaboutConfig ``config``, also reset as car_1 of it, so that a parameter
    the config rules out fails too, ``gap-acceptance:speed=9`` with v_max = 5 m/s) and given once;
    a ValueError otherwise."""
    specs = [item.strip() for item in str(text).split(",")]
    if not all(specs):
        raise ValueError(
            f"--opponent must name one or more opponents separated by single commas, got {text!r} "
            "(an empty item)"
        )
    canonical = []
    for spec in specs:
        try:
            resolved = canonical_spec(spec)
            if config is not None:
                make_policy(spec).reset("car_1", config, seed=0)
        except (ValueError, TypeError) as error:
            raise type(error)(f"opponent {spec!r}: {error}") from None
        if resolved in canonical:
            raise ValueError(f"--opponent names {spec!r} ({resolved}) twice")
        canonical.append(resolved)
    return canonical
