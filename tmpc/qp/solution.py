"""A solver's answer and a caller's warm start, in tmpc's conventions.

These two records are what every layer above the QP exchanges: the solver
adapters return a :class:`Solution`, polishing and the execution loop refine
one, and a :class:`WarmStart` carries a guess (primal, dual or working set)
down to a backend. They live beside :class:`~tmpc.qp.program.QP` so that code
which solves on an active set never needs to import the solver layer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import InvalidProblemError
from tmpc.qp.certificate import Certificate
from tmpc.qp.program import QP

__all__ = [
    "STATUS_FAILED",
    "STATUS_INFEASIBLE",
    "STATUS_MAX_ITER",
    "STATUS_OPTIMAL",
    "STATUS_UNBOUNDED",
    "STATUS_UNCERTIFIED",
    "Solution",
    "WarmStart",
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
    exact_time:
        Seconds :func:`tmpc.solvers.solve` spent making an ε-optimal answer exact
        (the vertex of its active set, or an exact re-solve); not in :attr:`total_time`,
        which is the backend's own time.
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
    exact_time: float = 0.0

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
