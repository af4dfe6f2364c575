"""Run independent jobs (encounters, pairings, dataset shards) on worker processes, in order.

Results come back in the order of the inputs whatever the worker count, so a seeded experiment
gives the same figures with 1 or N workers.
"""

from __future__ import annotations

import multiprocessing
from typing import Callable, Iterable, Iterator, TypeVar

from tqdm.auto import tqdm

Item = TypeVar("Item")
Result = TypeVar("Result")

BACKENDS = ("local",)


def _init_worker() -> None:
    """One thread per worker process: the workers already use every core between them."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def imap_ordered(
    function: Callable[[Item], Result],
    items: Iterable[Item],
    workers: int = 1,
    backend: str = "local",
    description: str | None = None,
    total: int | None = None,
) -> Iterator[Result]:
    """Yield ``function(item)`` for each item, in input order, with a progress bar.

    ``function`` must be a picklable module-level function when ``workers > 1``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known backends: {list(BACKENDS)}")
    items = list(items)
    bar = tqdm(total=total or len(items), desc=description, disable=description is None, unit="job")
    try:
        if workers == 1:
            for item in items:
                yield function(item)
                bar.update()
            return
        context = multiprocessing.get_context("spawn")
        with context.Pool(workers, initializer=_init_worker) as pool:
            for result in pool.imap(function, items, chunksize=1):
                yield result
                bar.update()
    finally:
        bar.close()
