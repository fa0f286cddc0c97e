"""What bounds a backend call: the common ``time_limit`` setting, the settings check, the clocks.

* ``time_limit`` — seconds that one backend call may run, :data:`DEFAULT_TIME_LIMIT`
  unless given (``math.inf``: no wall-time limit, the iteration cap alone). An
  adapter whose backend has a wall-time limit of its own passes it there
  (:attr:`SolverAdapter.time_limit_option <tmpc.solvers.base.SolverAdapter.time_limit_option>`);
  for the others the iteration cap of its ``default_settings`` is the bound. A
  call that a limit stops ends with the status ``"max_iter"``, the backend's
  reason in ``raw_status``. A retry inside an adapter (a warm start that failed,
  solved again cold) is not started once ``time_limit`` is spent
  (:meth:`Timer.expired`).
* :func:`backend_settings` — a caller's settings merged into an adapter's
  defaults: an unknown key raises :class:`~tmpc.errors.ConfigError` naming it,
  the solver and the keys it accepts, before it reaches the backend (whose
  ``TypeError`` would read as a crash of the backend).
* :class:`Timer` — the two clocks of a :class:`~tmpc.qp.solution.Solution`
  (set-up and solve), and the time limit; :func:`stopwatch` times a block.
"""

from __future__ import annotations

import difflib
import math
import time
from collections.abc import Callable, Collection, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from tmpc.errors import ConfigError

__all__ = [
    "DEFAULT_TIME_LIMIT",
    "LONGEST_LIMIT",
    "TIME_LIMIT",
    "Timer",
    "backend_settings",
    "public_names",
    "stopwatch",
    "time_limit",
]

#: Name of the common setting.
TIME_LIMIT = "time_limit"
#: Seconds one backend call may run unless the settings say otherwise: far above any
#: solve of tmpc's robots and qpbenchmark's MPC problems (at most a few seconds),
#: far below the minutes a stalled backend would run.
DEFAULT_TIME_LIMIT = 10.0
#: The limit handed to a backend for ``time_limit = math.inf`` (seconds, about 30 years):
#: every backend takes a finite number, not all take infinity.
LONGEST_LIMIT = 1e9

_BACKEND_OPTIONS: dict[str, frozenset[str]] = {}


def time_limit(value: Any) -> float:
    """``value`` as a time limit in seconds: a positive number (``math.inf`` allowed)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ConfigError(
            f"setting {TIME_LIMIT}={value!r} is not a positive number of seconds: give e.g. "
            f"{DEFAULT_TIME_LIMIT} (the default), or math.inf for the iteration cap alone"
        )
    return float(value)


def public_names(settings: Any) -> list[str]:
    """The public attribute names of a backend's settings object: its option names."""
    return [name for name in dir(settings) if not name.startswith("_")]


def _unknown(
    solver: str, keys: list[str], defaults: Collection[str], backend: Collection[str]
) -> str:
    """The message for unknown settings ``keys``: the solver, and the keys it accepts."""
    known = [*defaults, TIME_LIMIT, *backend]
    named = []
    for key in keys:
        close = difflib.get_close_matches(key, known, n=1)
        named.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    own = ", ".join(sorted({*defaults, TIME_LIMIT}))
    other = sorted(set(backend) - {*defaults, TIME_LIMIT})
    options = f", or one of its backend's other options: {', '.join(other)}" if other else ""
    plural = "s" if len(keys) > 1 else ""
    return (
        f"unknown {solver} setting{plural} {', '.join(named)}: {solver} accepts tmpc's "
        f"settings ({own}){options}; see the adapter's documentation (tmpc.solvers.{solver}_)"
    )


def backend_settings(
    solver: str,
    defaults: Mapping[str, Any],
    options: Callable[[], Collection[str]],
    settings: Mapping[str, Any],
    native: str | None,
) -> tuple[dict[str, Any], float]:
    """``defaults`` updated with ``settings`` and checked: ``(backend settings, time limit)``.

    Parameters
    ----------
    solver:
        The solver's name, for messages.
    defaults:
        The adapter's ``default_settings``.
    options:
        Returns the backend's own option names that the adapter passes through
        (called only when a key is not in ``defaults``; cached per solver).
    settings:
        The caller's settings.
    native:
        The backend's wall-time option, or ``None`` where it has none.

    Returns
    -------
    tuple
        The settings of the adapter's backend call, without ``time_limit`` but
        with ``native`` set to it (at most :data:`LONGEST_LIMIT`) unless the
        settings give ``native`` themselves; and the time limit in seconds.

    Raises
    ------
    ConfigError
        For a key that is neither in ``defaults``, ``time_limit`` nor a backend
        option (all such keys named), and for a ``time_limit`` that is not a
        positive number.
    """
    merged = {**defaults, **settings}
    limit = merged.pop(TIME_LIMIT, DEFAULT_TIME_LIMIT)
    if type(limit) is not float or not limit > 0.0:  # the check, skipped on the hot path
        limit = time_limit(limit)
    if not merged.keys() <= defaults.keys():
        backend = _BACKEND_OPTIONS.get(solver)
        if backend is None:
            backend = _BACKEND_OPTIONS[solver] = frozenset(options())
        unknown = sorted(map(str, merged.keys() - defaults.keys() - backend))
        if unknown:
            raise ConfigError(_unknown(solver, unknown, defaults.keys() - {TIME_LIMIT}, backend))
    if native is not None and native not in merged:
        merged[native] = min(limit, LONGEST_LIMIT)
    return merged, limit


class _Phase:
    """A clock that adds the seconds spent inside each ``with`` block (``time.perf_counter``)."""

    __slots__ = ("_start", "seconds")

    def __init__(self) -> None:
        self.seconds = 0.0
        self._start = 0.0  # 0 outside a block

    def __enter__(self) -> None:
        self._start = time.perf_counter()

    def __exit__(self, *exc_info: object) -> None:
        self.seconds += time.perf_counter() - self._start
        self._start = 0.0

    def elapsed(self) -> float:
        """The seconds so far, the block running now included."""
        running = time.perf_counter() - self._start if self._start else 0.0
        return self.seconds + running


class Timer:
    """The clocks of a :class:`~tmpc.qp.solution.Solution`, handed by the template to each call.

    ``with timer.setup:`` wraps converting the QP and setting the backend up
    (``Solution.setup_time``), ``with timer.solve:`` the backend's solve calls
    (``Solution.solve_time``); blocks of the same clock add up (a retry).
    ``time_limit`` is the ``time_limit`` setting in seconds.
    """

    __slots__ = ("setup", "solve", "time_limit")

    def __init__(self, time_limit: float = math.inf) -> None:
        self.setup = _Phase()
        self.solve = _Phase()
        self.time_limit = time_limit

    def expired(self) -> bool:
        """True once the solve calls have spent ``time_limit`` (inside a block too): no retry."""
        return self.solve.elapsed() >= self.time_limit


@contextmanager
def stopwatch() -> Iterator[list[float]]:
    """Measure a block with ``time.perf_counter``; the elapsed seconds land in ``[0]``."""
    elapsed = [0.0]
    start = time.perf_counter()
    try:
        yield elapsed
    finally:
        elapsed[0] = time.perf_counter() - start
