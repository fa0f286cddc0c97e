"""What the range-space kernel precomputes, its codes, and the stage shift of working sets.

The math is in :mod:`tmpc.qp.range_space` (the kernel itself); this module holds
the data both kernels read (the compiled one and the NumPy reference of
:mod:`tmpc.qp.range_space_ref`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular

from tmpc.errors import InvalidProblemError
from tmpc.qp.certificate import PROFILES, Tolerances
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.rows import RowMetadata

__all__ = [
    "MAX_REPAIR_ROUNDS",
    "PIVOT_TOLERANCE",
    "SPARSE_DENSITY",
    "Candidate",
    "Failure",
    "RangeSpaceData",
    "StepCode",
    "shift_map",
    "stage_shift",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: A Cholesky pivot of ``S_WW`` below this times its diagonal entry ``S_jj`` (the squared
#: sine of the angle between row j and the span of the earlier rows, in the P⁻¹ metric)
#: rejects the working set as dependent.
PIVOT_TOLERANCE = 1e-12
#: Repair rounds after the first solve of a candidate set.
MAX_REPAIR_ROUNDS = 2
#: Density (non-zeros / entries) under which the compiled kernel stores a map sparse.
SPARSE_DENSITY = 0.3


class Candidate(IntEnum):
    """Which candidate working set gave the accepted answer."""

    #: The previous accepted set, shifted by one stage (:func:`shift_map`).
    PREVIOUS = 0
    #: The predicted set (rows with probability >= the threshold).
    PREDICTED = 1
    #: A fallback solver's active set (the controller's DAQP), made exact here.
    FALLBACK = 2
    #: The dual active-set method (:mod:`tmpc.qp.dual_active_set`), warm-started from the
    #: predicted set (or the shifted previous set, or none) when neither was right.
    ACTIVE_SET = 3


class Failure(IntEnum):
    """Why a candidate set gave no certified answer (the kernel's negative return codes)."""

    #: ``S_WW`` is singular or nearly so: the rows are dependent.
    DEPENDENT = -1
    #: Still not certified after the last repair round.
    UNCERTIFIED = -2
    #: More rows than variables: they cannot be independent.
    TOO_MANY = -3
    #: Not certified, and no row to drop or add (a numerical failure).
    STUCK = -4
    #: The dual active-set method found a Farkas ray: the QP at θ is infeasible.
    INFEASIBLE = -5
    #: The dual active-set method reached its iteration cap.
    ITERATION_CAP = -6
    #: The dual active-set method could not take a step (rounding, a failed factor).
    NUMERICAL = -7


class StepCode(IntEnum):
    """What the kernel's ``step`` returns when no candidate answered (``< 0``)."""

    #: Numerical trouble (ill-conditioned ``S_WW``, the iteration cap): use a solver.
    NUMERICAL = -1
    #: The active-set method's Farkas ray says the QP at θ is infeasible (``kernel.ray``).
    INFEASIBLE = -2


def shift_map(rows: RowMetadata) -> IntArray:
    """Per row ``j``, the row whose previous status row ``j`` inherits when time moves on.

    Row ``j`` of stage ``k`` takes the status of the row of stage ``k + 1`` that limits
    the same quantity from the same side (the ``i``-th such row of a stage matches the
    ``i``-th of the next); a row with no such successor (its quantity's last stage,
    or no stage at all) keeps its own status. ``shifted = previous[shift_map(rows)]``
    is the warm start every MPC practitioner uses, as a working set.
    """
    return stage_shift(rows.stage, rows.quantity, rows.side)


def stage_shift(stage: ArrayLike, quantity: Sequence[str], side: ArrayLike) -> IntArray:
    """:func:`shift_map` from the rows' ``stage``, ``quantity`` and ``side`` arrays."""
    stages, sides = np.asarray(stage, dtype=np.int64), np.asarray(side, dtype=np.int64)
    count: dict[tuple[str, int, int], int] = {}
    keys: list[tuple[str, int, int, int]] = []
    for j in range(len(quantity)):
        key = (quantity[j], int(sides[j]), int(stages[j]))
        occurrence = count[key] = count.get(key, -1) + 1
        keys.append((*key, occurrence))
    where = {key: j for j, key in enumerate(keys)}
    source = np.arange(len(quantity), dtype=np.int64)
    for j, (name, row_side, row_stage, occurrence) in enumerate(keys):
        if row_stage >= 0:
            source[j] = where.get((name, row_side, row_stage + 1, occurrence), j)
    return source


@dataclass(frozen=True, eq=False)
class RangeSpaceData:
    """What the range-space kernel precomputes once for a :class:`ParametricQP`.

    All arrays are C-contiguous float64 (``shift`` int64). With ``P = LLᵀ``,
    ``V = L⁻¹Gᵀ``: ``S = VᵀV`` and ``gain = (L⁻ᵀV)ᵀ``, so that ``S`` is symmetric
    positive semidefinite by construction.

    Attributes
    ----------
    qp:
        The QP family (``P``, ``G``, the maps θ ↦ ``q`` and θ ↦ ``h``, the rows).
    z0, z_theta:
        ``(n,)``, ``(n, d)``: θ ↦ the unconstrained optimum ``z_u = -P⁻¹q(θ)``.
    gain:
        ``(m, n)``: ``G P⁻¹``, row ``i`` is column ``i`` of ``M = P⁻¹Gᵀ``.
    S:
        ``(m, m)``: ``G P⁻¹ Gᵀ``.
    shift:
        ``(m,)``: :func:`shift_map` of the QP's rows.
    tolerances:
        The certificate's tolerances (the ``exact`` profile by default).
    n, m, d:
        Sizes of z, of the inequality rows, of θ (set from ``qp``).
    """

    qp: ParametricQP
    z0: FloatArray
    z_theta: FloatArray
    gain: FloatArray
    S: FloatArray
    shift: IntArray
    tolerances: Tolerances
    n: int = field(init=False)
    m: int = field(init=False)
    d: int = field(init=False)

    def __post_init__(self) -> None:
        for name, size in (("n", self.qp.n), ("m", self.qp.m), ("d", self.qp.n_params)):
            object.__setattr__(self, name, size)

    @classmethod
    def of(cls, qp: ParametricQP, tolerances: Tolerances | None = None) -> RangeSpaceData:
        """Precompute the kernel's data for ``qp`` (positive definite P, no equality rows)."""
        if qp.A is not None:
            raise InvalidProblemError(
                f"{qp.name}: the range-space kernel handles inequality rows only, and this QP "
                f"has {qp.p} equality rows; use tmpc.solvers.solve (or eliminate the equalities)"
            )
        try:
            L = np.linalg.cholesky(qp.P)
        except np.linalg.LinAlgError:
            raise InvalidProblemError(
                f"{qp.name}: the range-space kernel needs a positive definite P, and P is only "
                "semidefinite; add a small cost on every variable or use tmpc.solvers.solve"
            ) from None

        def p_inverse(b: FloatArray) -> FloatArray:
            return solve_triangular(L, solve_triangular(L, b, lower=True), lower=True, trans="T")

        V = solve_triangular(L, qp.G.T, lower=True)
        S = V.T @ V
        contiguous = np.ascontiguousarray
        return cls(
            qp=qp,
            z0=contiguous(-p_inverse(qp.q0)),
            z_theta=contiguous(-p_inverse(qp.q_theta)),
            gain=contiguous(solve_triangular(L, V, lower=True, trans="T").T),
            S=contiguous(0.5 * (S + S.T)),
            shift=shift_map(qp.rows),
            tolerances=tolerances if tolerances is not None else PROFILES["exact"],
        )

    def arrays(self) -> dict[str, Any]:
        """The arrays by name, as the compiled kernel's constructor takes them."""
        qp = self.qp
        given = {name: getattr(qp, name) for name in ("P", "G", "q0", "q_theta", "h0", "h_theta")}
        derived = {name: getattr(self, name) for name in ("z0", "z_theta", "gain", "S", "shift")}
        return {name: np.ascontiguousarray(value) for name, value in (given | derived).items()}

    def tolerance_tuple(self) -> tuple[float, float, float, float]:
        """``(primal, dual, gap, relative)``: the floors and relative part the kernel checks."""
        tol = self.tolerances
        return (tol.primal, tol.dual, tol.gap, tol.relative)
