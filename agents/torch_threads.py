"""torch, imported in one place and held to one thread.

The package's nets are small (an MLP of a few hundred units) and decide one state at a time; for
them torch's thread pool costs far more than it gives: 13-14 ms per PPO decision with the default
thread count on two cores, 0.4-0.5 ms with one thread. Every module that runs a net imports torch
through :func:`import_torch`, which sets one thread the first time, so in-process runs (``demo``,
``record``, ``play``, ``tournament --workers 1``, the Gymnasium view with ``opponent="ppo"``) are
as fast as pool workers. A later ``torch.set_num_threads(n)`` by the user is left alone.
"""

from __future__ import annotations

from agents.errors import MissingExtraError

_limited = False


def set_torch_threads(threads: int = 1) -> None:
    """Set torch's intra-op thread count (one by default)."""
    torch = import_torch()
    torch.set_num_threads(threads)


def import_torch():
    """The torch module, held to one thread the first time it is imported through here; a clear
    ImportError naming the extras when torch is not installed."""
    global _limited
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is installed wherever the tests run
        raise MissingExtraError(
            "this part of roundabout-env runs neural networks with torch: pip install torch==2.13.0 "
            "(the CPU build) first, or the 'rl' / 'explicit' extra"
        ) from None
    if not _limited:
        _limited = True
        torch.set_num_threads(1)
    return torch
