"""Shared timing discipline of the benchmarks.

* :func:`single_thread` pins BLAS (threadpoolctl) and PyTorch to one thread, so
  that solvers and models are compared on equal footing and the numbers do not
  depend on what else the machine runs on its other core.
* :func:`median_time` repeats a call and returns the median wall time
  (``time.perf_counter``) and the result of the median call (so a breakdown
  read from that result belongs to a typical call, not to an outlier).
* :func:`round_robin` times several methods on one stream of instances the way
  a controller meets them: instance after instance, every method once per
  instance (their order rotating), ``repeats`` separate passes over the whole
  stream, so that no method ever sees the same instance twice in a row and a
  method with state (a hot-started workspace, a previous-step guess) starts
  every call from the previous instance of the stream. Each call is timed as
  wall time (``time.perf_counter_ns``) around exactly the call a user makes.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from tmpc.errors import TmpcError

__all__ = ["Timed", "median_time", "round_robin", "single_thread"]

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


@dataclass
class Timed(Generic[T]):
    """The timed calls of one method on one instance, one per pass of :func:`round_robin`.

    Attributes
    ----------
    ns:
        Wall time of each call, in nanoseconds, in pass order.
    outcomes:
        What each call returned, or the :class:`~tmpc.errors.TmpcError` it raised.
    """

    ns: list[int] = field(default_factory=list)
    outcomes: list[T | TmpcError] = field(default_factory=list)

    def median(self) -> tuple[float, T | TmpcError]:
        """``(median seconds, outcome of the median call)`` (lower middle for even counts)."""
        middle = sorted(range(len(self.ns)), key=self.ns.__getitem__)[(len(self.ns) - 1) // 2]
        return statistics.median(self.ns) * 1e-9, self.outcomes[middle]


def round_robin(
    calls: Mapping[str, Callable[[int], T]],
    n: int,
    repeats: int,
    warmup: int = 0,
    progress: Callable[[int], object] | None = None,
    after: Mapping[str, Callable[[int, Any], Any]] | None = None,
) -> dict[str, list[Timed[Any]]]:
    """Every method of ``calls`` on instances ``0..n-1``, interleaved; ``{method: [Timed]}``.

    ``calls[method](i)`` is the call a user makes for instance ``i``, timed alone.
    First ``warmup`` untimed rounds run the *last* instances of the stream (so the
    first timed call follows its predecessor ``n - 1``, as in every later pass),
    then ``repeats`` passes run instance after instance, each method once per
    instance, in an order rotated by one method per instance (none always runs
    right after another). A :class:`~tmpc.errors.TmpcError` is the call's outcome;
    any other exception propagates. ``progress(i)`` is called after each instance
    of the first pass. ``after[method](i, outcome)``, when given, runs right after
    the clock stops (untimed) and its value is stored instead of the outcome: it
    copies what a stateful method overwrites on its next call.
    """
    names = list(calls)
    timed: dict[str, list[Timed[Any]]] = {name: [Timed() for _ in range(n)] for name in names}
    keep = after or {}
    for i in range(max(n - warmup, 0), n):
        for name in names:
            _call(calls[name], i)
    counter = time.perf_counter_ns
    for repeat in range(max(repeats, 1)):
        for i in range(n):
            shift = (repeat * n + i) % len(names)
            for name in names[shift:] + names[:shift]:
                call = calls[name]
                start = counter()
                try:  # inline: the timed region holds the call alone (a try costs nothing)
                    outcome: T | TmpcError = call(i)
                except TmpcError as error:
                    outcome = error
                elapsed = counter() - start
                record = timed[name][i]
                record.ns.append(elapsed)
                record.outcomes.append(keep[name](i, outcome) if name in keep else outcome)
            if progress is not None and repeat == 0:
                progress(i)
    return timed


def _call(call: Callable[[int], T], i: int) -> T | TmpcError:
    """``call(i)``, or the tmpc error it raised."""
    try:
        return call(i)
    except TmpcError as error:
        return error
