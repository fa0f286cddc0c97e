"""What every solver adapter shares: the warm start, the solution, the registry.

An adapter is one file per backend (``tmpc/solvers/<name>_.py``) holding a
subclass of :class:`SolverAdapter` registered with :func:`register`. It turns a
:class:`~tmpc.qp.QP` into the backend's data, calls it, and returns a raw
:class:`Solution` with the duals in tmpc's convention (``y >= 0`` for the rows
``G z <= h`` in row order). :func:`tmpc.solvers.solve` certifies the result.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from tmpc.certificate import Certificate
from tmpc.errors import InvalidProblemError, SolverNotAvailableError
from tmpc.qp import QP

__all__ = [
    "STATUS_FAILED",
    "STATUS_INFEASIBLE",
    "STATUS_MAX_ITER",
    "STATUS_OPTIMAL",
    "STATUS_UNBOUNDED",
    "Solution",
    "SolverAdapter",
    "WarmStart",
    "get_adapter",
    "register",
    "registered",
    "stopwatch",
]

STATUS_OPTIMAL = "optimal"
STATUS_INFEASIBLE = "infeasible"
STATUS_UNBOUNDED = "unbounded"
STATUS_MAX_ITER = "max_iter"
STATUS_FAILED = "failed"
#: Set by :func:`tmpc.solvers.solve` when the backend claimed success but the
#: answer failed certification.
STATUS_UNCERTIFIED = "uncertified"


@dataclass(frozen=True)
class WarmStart:
    """What a caller believes about the solution before solving.

    Attributes
    ----------
    x:
        ``(n,)`` primal guess, or ``None``.
    y:
        ``(m,)`` guess of the inequality duals, or ``None``.
    active:
        ``(m,)`` boolean mask of the rows believed active at the optimum (an
        initial working set). Rows are one-sided, so the mask also says which
        side of a two-sided limit is active. ``None`` when unknown.
    """

    x: NDArray[np.float64] | None = None
    y: NDArray[np.float64] | None = None
    active: NDArray[np.bool_] | None = None

    def check(self, qp: QP) -> WarmStart:
        """Validate shapes and finiteness against ``qp``; returns ``self``."""
        for name, size in (("x", qp.n), ("y", qp.m), ("active", qp.m)):
            value = getattr(self, name)
            if value is None:
                continue
            if np.shape(value) != (size,):
                raise InvalidProblemError(
                    f"warm_start.{name} has shape {np.shape(value)}, expected ({size},)"
                )
            if name != "active" and not np.all(np.isfinite(value)):
                raise InvalidProblemError(f"warm_start.{name} has NaN or infinite entries")
        if self.active is not None and self.active.dtype != np.bool_:
            raise InvalidProblemError("warm_start.active must be a boolean mask over the rows")
        return self

    @property
    def empty(self) -> bool:
        """True when the warm start carries no information."""
        return self.x is None and self.y is None and self.active is None


@dataclass
class Solution:
    """A solver's answer to a QP, in tmpc's conventions.

    Attributes
    ----------
    x:
        ``(n,)`` primal solution (``None`` when the solver returned none).
    y:
        ``(m,)`` duals of the inequality rows ``G z <= h``, in row order, ``>= 0``.
    y_eq:
        ``(p,)`` duals of the equality rows ``A z = b``.
    status:
        One of ``"optimal"``, ``"infeasible"``, ``"unbounded"``, ``"max_iter"``,
        ``"failed"``, ``"uncertified"``.
    solver:
        The adapter's name.
    iterations:
        Iterations reported by the backend (``-1`` when it reports none).
    setup_time:
        Seconds spent converting the QP into the backend's data and setting it up.
    solve_time:
        Seconds spent inside the backend's solve call.
    warm_start_used:
        True only when the backend really consumed (part of) the warm start.
    raw_status:
        The backend's own status code or message, for diagnostics.
    certificate:
        Filled by :func:`tmpc.solvers.solve` when it certifies the answer.
    """

    x: NDArray[np.float64] | None
    y: NDArray[np.float64] | None
    y_eq: NDArray[np.float64] | None
    status: str
    solver: str
    iterations: int = -1
    setup_time: float = 0.0
    solve_time: float = 0.0
    warm_start_used: bool = False
    raw_status: Any = None
    certificate: Certificate | None = field(default=None, repr=False)

    @property
    def total_time(self) -> float:
        """``setup_time + solve_time`` in seconds."""
        return self.setup_time + self.solve_time

    @property
    def optimal(self) -> bool:
        """True when the status is optimal (and, if certified, the certificate holds)."""
        if self.status != STATUS_OPTIMAL or self.x is None:
            return False
        return self.certificate is None or self.certificate.optimal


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
