"""Opponents by spec, for ``roundabout reproduce --opponent`` and ``roundabout tournament``.

A spec is a policy name known to :func:`agents.make_policy`, optionally followed by its
parameters as ``:key=value`` pairs: ``quantal:k=2:temperature=1``, ``noisy:epsilon=0.1``,
``switching:at=2.5``, ``gap-acceptance:critical_gap=3``. A value is read as an integer, a
number, ``true``/``false``, ``none`` or else as text (``switching:when=close``).

The **canonical spec** of a policy (:func:`canonical_spec`) is its name and every parameter it
resolved, defaults included, sorted (``quantal:k=1:temperature=1.0``): the results of an
opponent are stored under it, so results of other parameters, or of changed defaults, are never
mixed. The paper's test opponent ``mixed`` (no parameters) is just ``mixed``.
"""

from __future__ import annotations

import json
import re

from agents.registry import make_policy

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _value(text: str):
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered == "none":
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return text.strip("\"'")
    return value if isinstance(value, (int, float)) else text


def parse_spec(spec: str) -> tuple[str, dict]:
    """(name, parameters) of a spec ``NAME[:key=value...]``; a ValueError for a malformed one."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"an opponent spec must be a non-empty string, got {spec!r}")
    name, *pairs = spec.strip().split(":")
    kwargs = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not _KEY.fullmatch(key) or not text:
            raise ValueError(
                f"policy spec {spec!r}: {pair!r} is not key=value; write NAME:key=value:key=value, "
                "e.g. quantal:k=2:temperature=1"
            )
        if key in kwargs:
            raise ValueError(f"policy spec {spec!r}: parameter {key!r} given twice")
        kwargs[key] = _value(text)
    return name, kwargs


def make_opponent(spec: str):
    """A fresh policy from a spec (an unknown name or a bad parameter is a clear error)."""
    name, kwargs = parse_spec(spec)
    return make_policy(name, **kwargs)


def canonical_spec(spec: str) -> str:
    """The spec with every parameter the policy resolved, sorted; the name alone for a policy
    without parameters (``mixed``)."""
    name, _ = parse_spec(spec)
    params = getattr(make_opponent(spec), "params", None)
    if not params:
        return spec.strip()
    return ":".join([name] + [f"{key}={value}" for key, value in sorted(params.items()) if value is not None])


def spec_slug(spec: str) -> str:
    """A file-name-safe form of a canonical spec: ``quantal:k=1:temperature=1.0`` ->
    ``quantal_k1_temperature1.0``."""
    return re.sub(r"[^A-Za-z0-9._-]", "", canonical_spec(spec).replace(":", "_"))


def parse_opponents(text: str) -> list[str]:
    """The canonical specs of a comma-separated list, each built once (so a bad one fails before
    any work) and given once; a ValueError otherwise."""
    specs = [item.strip() for item in str(text).split(",") if item.strip()]
    if not specs:
        raise ValueError(f"--opponent must name at least one opponent, got {text!r}")
    canonical = []
    for spec in specs:
        try:
            resolved = canonical_spec(spec)
        except (ValueError, TypeError) as error:
            raise type(error)(f"opponent {spec!r}: {error}") from None
        if resolved in canonical:
            raise ValueError(f"--opponent names {spec!r} ({resolved}) twice")
        canonical.append(resolved)
    return canonical
