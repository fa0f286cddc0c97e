"""Run independent tasks here, on local processes, or on a Dask cluster.

:func:`run_tasks` maps a module-level function over picklable tasks and yields
the results as they complete (any order). The tasks carry configs, not live
objects, so the same call works on a remote Dask worker that only has tmpc
installed:

* ``workers=1`` and no scheduler: in this process, in order (simplest to debug);
* ``workers=N``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``N``
  processes started with ``spawn`` (safe with threads, same on every OS);
* ``scheduler="tcp://host:8786"``: the tasks of a
  :class:`distributed.Client` connected to that scheduler.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from tmpc.errors import ConfigError

__all__ = ["run_tasks"]

T = TypeVar("T")
R = TypeVar("R")


def run_tasks(
    function: Callable[[T], R],
    tasks: Sequence[T],
    *,
    workers: int = 1,
    scheduler: str | None = None,
) -> Iterator[R]:
    """Yield ``function(task)`` for every task, as the results complete.

    Parameters
    ----------
    function:
        A module-level function (workers import it by name).
    tasks:
        Picklable task descriptions.
    workers:
        Local worker processes (``1``: run in this process). Ignored with a
        ``scheduler``, whose cluster decides.
    scheduler:
        Address of a Dask distributed scheduler, e.g. ``tcp://10.0.0.5:8786``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers <= 0:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if not tasks:
        return
    if scheduler is not None:
        yield from _run_dask(function, tasks, scheduler)
    elif workers == 1 or len(tasks) == 1:
        for task in tasks:
            yield function(task)
    else:
        yield from _run_processes(function, tasks, min(workers, len(tasks)))


def _run_processes(function: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterator[R]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(function, task) for task in tasks]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:  # interrupted or a task failed: do not wait for the queue
            for future in futures:
                future.cancel()


def _run_dask(function: Callable[[T], R], tasks: Sequence[T], scheduler: str) -> Iterator[R]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError as error:  # pragma: no cover - dask is a dependency
        raise ConfigError(
            f"--scheduler needs Dask distributed ({error}); pip install 'dask[distributed]'"
        ) from error
    try:
        # connect timeout: dask's `distributed.comm.timeouts.connect` (30 s by default)
        client = Client(scheduler, set_as_default=False)
    except OSError as error:
        raise ConfigError(
            f"cannot reach the Dask scheduler at {scheduler!r} ({error}); start one with "
            "`dask scheduler` and workers with `dask worker ADDRESS`, or drop --scheduler "
            "to use local processes"
        ) from error
    with client:
        futures: list[Any] = client.map(function, list(tasks), pure=False)
        try:
            for future in dask_as_completed(futures, loop=client.loop):
                yield future.result()
        finally:
            client.cancel(futures)
