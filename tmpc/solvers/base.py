"""What every solver adapter shares: the warm start, the solution, the registry.

An adapter is one file per backend (``tmpc/solvers/<name>_.py``) holding a
subclass of :class:`SolverAdapter` registered with :func:`register`. It turns a
:class:`~tmpc.qp.program.QP` into the backend's data, calls it, and returns a raw
:class:`Solution` with the duals in tmpc's convention (``y >= 0`` for the rows
``G z <= h`` in row order). :func:`tmpc.solvers.solve` certifies the result.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar

from tmpc.errors import SolverNotAvailableError
from tmpc.qp.program import QP
from tmpc.qp.solution import Solution, WarmStart

__all__ = [
    "SolverAdapter",
    "get_adapter",
    "register",
    "registered",
    "stopwatch",
]


class SolverAdapter(ABC):
    """One backend behind the common :func:`tmpc.solvers.solve` call.

    Class attributes
    ----------------
    name:
        The solver's name in :data:`tmpc.solvers.SOLVERS`.
    module:
        The Python module it needs (checked by :meth:`available`).
    install_hint:
        What to run when the module is missing.
    uses_primal_start, uses_dual_start, uses_working_set:
        Which parts of a :class:`WarmStart` the backend consumes.
    default_settings:
        Backend settings tmpc uses unless the caller overrides them (tight
        tolerances, silence).
    """

    name: ClassVar[str]
    module: ClassVar[str]
    install_hint: ClassVar[str]
    uses_primal_start: ClassVar[bool] = False
    uses_dual_start: ClassVar[bool] = False
    uses_working_set: ClassVar[bool] = False
    default_settings: ClassVar[dict[str, Any]] = {}

    @classmethod
    def available(cls) -> bool:
        """True when the backend's module imports."""
        try:
            importlib.import_module(cls.module)
        except ImportError:
            return False
        return True

    @abstractmethod
    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        """Solve ``qp`` and return a raw (uncertified) :class:`Solution`.

        ``settings`` is :attr:`default_settings` updated with the caller's.
        The adapter must not raise for an infeasible, unbounded or failed
        solve: it returns the matching status, and keeps any exception of the
        backend in ``raw_status``.
        """


_REGISTRY: dict[str, type[SolverAdapter]] = {}


def register(adapter: type[SolverAdapter]) -> type[SolverAdapter]:
    """Class decorator adding an adapter to the registry under ``adapter.name``."""
    _REGISTRY[adapter.name] = adapter
    return adapter


def registered() -> dict[str, type[SolverAdapter]]:
    """The registered adapters by name."""
    return dict(_REGISTRY)


_INSTANCES: dict[str, SolverAdapter] = {}


def get_adapter(name: str) -> SolverAdapter:
    """The adapter instance for ``name``, or a clear error."""
    adapter = _INSTANCES.get(name)
    if adapter is not None:
        return adapter
    if name not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY))
        raise SolverNotAvailableError(f"unknown solver {name!r}; choose one of: {known}")
    cls = _REGISTRY[name]
    if not cls.available():
        raise SolverNotAvailableError(
            f"solver {name!r} needs the Python module {cls.module!r}, which is not installed: "
            f"{cls.install_hint}"
        )
    adapter = _INSTANCES[name] = cls()
    return adapter


@contextmanager
def stopwatch() -> Iterator[list[float]]:
    """Measure a block with ``time.perf_counter``; the elapsed seconds land in ``[0]``."""
    elapsed = [0.0]
    start = time.perf_counter()
    try:
        yield elapsed
    finally:
        elapsed[0] = time.perf_counter() - start
