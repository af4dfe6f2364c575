"""Parameters that exist only at test time, in parametrize tables built at import.

A table entry that needs the config (a fixture) is ``Later(lambda cfg: ...)``; the test makes it
with ``resolve(value, cfg)``. A Later has no ``__name__``, so pytest ids it as it did the value it
stands for (argname + index).
"""

from __future__ import annotations


class Later:
    """A value made at test time by ``make(*args)``."""

    def __init__(self, make):
        self.make = make


def resolve(value, *args):
    """A Later made from ``args``; any other value as it is."""
    return value.make(*args) if isinstance(value, Later) else value
