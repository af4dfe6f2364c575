"""Run independent jobs (encounters, pairings, dataset shards) on worker processes, in order.

Results come back in the order of the inputs whatever the worker count or backend, so a seeded
experiment gives the same figures with 1 or N workers, locally or on Ray.

Backends:

* ``"local"``: ``workers`` processes of this machine (``multiprocessing``, spawn); ``workers=1``
  runs in this process.
* ``"ray"``: Ray tasks, at most ``workers`` in flight. ``address=None`` starts a local Ray with
  ``workers`` CPUs (and shuts it down at the end); an address (``"auto"``, ``"ray://host:10001"``,
  ``"host:6379"``) joins that cluster. An already initialised Ray is used as it is. Needs the
  ``distributed`` extra: ``pip install 'roundabout-env[distributed]'``.
"""

from __future__ import annotations

import collections
import multiprocessing
import socket
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from tqdm.auto import tqdm

from agents.errors import MissingExtraError, UsageError

Item = TypeVar("Item")
Result = TypeVar("Result")

BACKENDS = ("local", "ray")
_END = object()


def _call_in_worker(function, item):
    """Run one job in a Ray worker (torch, where a job uses it, is held to one thread by
    :mod:`agents.torch_threads`, in every process alike)."""
    return function(item)


def _import_ray():
    try:
        import ray
    except ImportError as error:
        raise MissingExtraError(
            f"backend='ray' needs Ray: pip install 'roundabout-env[distributed]' ({error})"
        ) from error
    return ray


#: How long to wait for the Ray cluster's head to accept a connection [s].
RAY_CONNECT_TIMEOUT = 10.0


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """A UsageError naming ``address`` unless its head node accepts a TCP connection within
    ``timeout`` seconds. Ray itself, given an address where nothing listens, retries for minutes
    while it prints warnings; this check gives up at once. ``"auto"`` (the cluster Ray finds on
    this machine) is left to Ray."""
    if address == "auto":
        return
    host, colon, port = address.removeprefix("ray://").rstrip("/").rpartition(":")
    if not colon or not host or not port.isdigit():
        raise UsageError(f"Ray address {address!r} must read HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as error:
        raise UsageError(
            f"cannot reach a Ray cluster at {address} ({error.strerror or error}; waited up to "
            f"{timeout:g} s): is it running (`ray start --head` prints its address)?"
        ) from None


def _ray_imap(function, items, workers: int, address: str | None) -> Iterator:
    """Ray tasks with at most ``workers`` in flight, yielded in input order."""
    import logging

    ray = _import_ray()
    started_here = False
    if not ray.is_initialized():
        if address is None:
            # address="local": a new local Ray, even when a cluster started by `ray start` is running here
            ray.init(
                address="local",
                num_cpus=workers,
                include_dashboard=False,
                logging_level=logging.WARNING,
                log_to_driver=False,
            )
        else:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        started_here = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_call_in_worker)
        function_ref = ray.put(function)
        pending: collections.deque = collections.deque()
        iterator = iter(items)

        def submit() -> None:
            item = next(iterator, _END)
            if item is not _END:
                pending.append(remote.remote(function_ref, item))

        for _ in range(workers):
            submit()
        while pending:
            result = ray.get(pending.popleft())
            submit()
            yield result
    finally:
        if started_here:
            ray.shutdown()


def imap_ordered(
    function: Callable[[Item], Result],
    items: Iterable[Item],
    workers: int = 1,
    backend: str = "local",
    description: str | None = None,
    total: int | None = None,
    address: str | None = None,
) -> Iterator[Result]:
    """Yield ``function(item)`` for each item, in input order, with a progress bar.

    ``function`` must be a picklable module-level function when ``workers > 1`` or on Ray.
    ``address`` is the Ray cluster to join (backend "ray" only; None: a local Ray).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known backends: {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError(f"address={address!r} is for backend='ray', not {backend!r}")
    if backend == "ray":
        _import_ray()  # a missing Ray fails here, before any job
        if address is not None:
            check_ray_address(address)
    items = list(items)
    bar = tqdm(total=total or len(items), desc=description, disable=description is None, unit="job")
    try:
        if backend == "ray":
            for result in _ray_imap(function, items, workers, address):
                yield result
                bar.update()
            return
        if workers == 1:
            for item in items:
                yield function(item)
                bar.update()
            return
        context = multiprocessing.get_context("spawn")
        with context.Pool(workers) as pool:
            for result in pool.imap(function, items, chunksize=1):
                yield result
                bar.update()
    finally:
        bar.close()
