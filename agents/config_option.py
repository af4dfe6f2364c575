"""The ``--config JSON`` option of the commands that run drivers on a road of another config
(``roundabout reproduce``, ``roundabout traffic``): RoundaboutConfig overrides as a JSON object."""

from __future__ import annotations

import json


def config_overrides(text: str | None) -> dict | None:
    """The ``--config`` JSON object, or None; a ValueError naming the problem otherwise."""
    if text is None:
        return None
    try:
        overrides = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(
            f"--config must be a JSON object of RoundaboutConfig fields, got {text!r} ({error})"
        ) from None
    if not isinstance(overrides, dict):
        raise ValueError(f"--config must be a JSON object of RoundaboutConfig fields, got {text!r}")
    return overrides
