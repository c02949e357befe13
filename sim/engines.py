"""Where per-item work runs: ``local`` processes or a Ray cluster (``ray``, the optional ``cluster`` extra).

:func:`imap_unordered` maps one picklable, module-level function over items and
yields the results as they finish, whatever the engine, so the caller (one
loop: progress bar, writing, totals) is the same for both.  Ray is imported
only when the ``ray`` engine is asked for.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from sim.defaults import ENGINES

RAY_WINDOW = 2  # tasks in flight per parallel slot (keeps workers busy, bounds the results held)


class EngineError(RuntimeError):
    """An engine cannot run (ray missing, cluster unreachable)."""


def default_workers() -> int:
    """Local worker processes by default: every CPU of this machine."""
    return os.cpu_count() or 1


def imap_unordered(
    fn: Callable[[Any], Any],
    items: list,
    engine: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
) -> Iterator[Any]:
    """``fn(item)`` for every item, yielded in completion order.

    ``local``: ``workers`` spawned processes (default :func:`default_workers`; 1 runs in this process).
    ``ray``: Ray tasks of one CPU each, at most ``workers`` at a time (default: the cluster's CPUs), on
    the cluster at ``ray_address`` (``auto``, ``ray://host:10001``) or, without one, on a local Ray
    instance started here with ``workers`` CPUs (and stopped at the end).  An instance already
    initialised in this process (``ray.init``) is used as it is.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if engine == "ray":
        return _ray(fn, items, workers, ray_address)
    if ray_address is not None:
        raise ValueError("--ray-address needs --engine ray")
    return _local(fn, items, workers or default_workers())


def _local(fn: Callable[[Any], Any], items: list, workers: int) -> Iterator[Any]:
    if workers <= 1 or len(items) <= 1:
        yield from map(fn, items)
        return
    with mp.get_context("spawn").Pool(min(workers, len(items))) as pool:
        yield from pool.imap_unordered(fn, items)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise EngineError(
            "the ray engine needs Ray: pip install 'grasp-detect[cluster]' (or pip install ray)"
        ) from exc
    return ray


def _ray(fn: Callable[[Any], Any], items: list, workers: int | None, address: str | None) -> Iterator[Any]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        options: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
        if address:
            options["address"] = address
        else:
            options["num_cpus"] = workers or default_workers()
        try:
            ray.init(**options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineError(f"cannot start or reach Ray ({address or 'local'}): {exc}") from exc
        started = True
    pending: list = []
    try:
        slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        task = ray.remote(num_cpus=1)(fn)
        todo: Iterable = iter(items)
        for item in todo:
            pending.append(task.remote(item))
            if len(pending) >= slots * RAY_WINDOW:
                break
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for item in todo:  # refill the window
                pending.append(task.remote(item))
                break
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref)
        if started:
            ray.shutdown()
