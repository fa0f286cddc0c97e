"""Shared timing discipline of the benchmarks.

* :func:`single_thread` pins BLAS (threadpoolctl) and PyTorch to one thread, so
  that solvers and models are compared on equal footing and the numbers do not
  depend on what else the machine runs on its other core.
* :func:`median_time` repeats a call and returns the median wall time
  (``time.perf_counter``) and the result of the median call (so a breakdown
  read from that result belongs to a typical call, not to an outlier).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

__all__ = ["median_time", "single_thread"]

T = TypeVar("T")


@contextmanager
def single_thread() -> Iterator[None]:
    """BLAS and PyTorch limited to one thread inside the block.

    threadpoolctl limits only the BLAS libraries already loaded, and SciPy
    loads its own OpenBLAS when ``scipy.linalg`` is first imported: it is
    imported here first, or a lazy import inside the timed code would run
    multi-threaded (on a busy 2-core machine OpenBLAS's spinning threads turn
    a 20 µs triangular solve into milliseconds).
    """
    import scipy.linalg  # noqa: F401  (loads SciPy's BLAS before the limit applies)
    from threadpoolctl import threadpool_limits

    torch_threads = None
    try:
        import torch

        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
    except ImportError:
        torch = None  # type: ignore[assignment]
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        if torch is not None and torch_threads is not None:
            torch.set_num_threads(torch_threads)


def median_time(
    call: Callable[[], T], repeats: int, before: Callable[[], object] | None = None
) -> tuple[float, T]:
    """``(median seconds over `repeats` calls, result of the median call)``.

    ``before``, when given, runs untimed before every call (e.g. to put a
    persistent solver workspace back into the state the call must start from).
    With an even number of repeats the result is the lower middle call's.
    """
    times: list[float] = []
    results: list[T] = []
    for _ in range(max(repeats, 1)):
        if before is not None:
            before()
        start = time.perf_counter()
        results.append(call())
        times.append(time.perf_counter() - start)
    middle = sorted(range(len(times)), key=times.__getitem__)[(len(times) - 1) // 2]
    return statistics.median(times), results[middle]
