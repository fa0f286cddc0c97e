"""DAQP (dual active-set), called directly so that a working set reaches it.

DAQP solves ``min ½xᵀHx + fᵀx`` s.t. ``blower <= A x <= bupper``, where the
first ``ms`` entries of the bounds are simple bounds on ``x[:ms]``. tmpc's
one-sided rows are merged back into that form, because that is the
formulation an expert would hand DAQP (halving the constraint count of box
constraints), and every benchmark compares against DAQP at its best:

* a row with a single non-zero ``a`` at column ``i`` becomes a simple bound on
  ``x[i]`` (upper when ``a > 0``, lower otherwise), scaled by ``1/|a|``;
* two rows ``g`` and ``-g`` (a two-sided limit, see ``RowMetadata.pair``)
  become one general constraint with both bounds;
* any other row is a general constraint with ``blower = -inf``;
* equality rows are general constraints with ``sense = 5``.

A :class:`~tmpc.solvers.WarmStart` working set becomes ``sense`` flags
(``1`` active upper, ``3`` active lower). DAQP rejects an overdetermined
working set (exit flag -6); the adapter then solves cold and reports
``warm_start_used = False``. Duals come back as DAQP's signed ``lam`` (``> 0``
upper active, ``< 0`` lower active) and are mapped to one ``y >= 0`` per row.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.qp import QP
from tmpc.solvers.base import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_OPTIMAL,
    STATUS_UNBOUNDED,
    Solution,
    SolverAdapter,
    WarmStart,
    register,
)

DAQP_INF = 1e30
SENSE_ACTIVE = 1
SENSE_LOWER = 2
SENSE_EQUALITY = 5
EXITFLAG_OVERDETERMINED = -6
_STATUS = {1: STATUS_OPTIMAL, 2: STATUS_OPTIMAL, -1: STATUS_INFEASIBLE, -3: STATUS_UNBOUNDED,
           -4: STATUS_MAX_ITER}


@dataclass(frozen=True)
class DaqpData:
    """A QP in DAQP's form, and the map back to tmpc's rows.

    Attributes
    ----------
    A:
        ``(n_general + p, n)`` general constraint rows, then equality rows.
    bupper, blower:
        ``(ms + n_general + p,)`` bounds, simple bounds first.
    sense:
        ``(ms + n_general + p,)`` int32 flags (``5`` for equalities).
    constraint:
        ``(m,)`` index of the DAQP constraint each tmpc row maps to.
    side:
        ``(m,)`` ``+1`` when the row is that constraint's upper bound, ``-1`` lower.
    scale:
        ``(m,)`` positive factor with ``row = side * scale * constraint row``.
    n_bounds:
        ``ms``: number of simple-bound entries (0 or n).
    """

    A: NDArray[np.float64]
    bupper: NDArray[np.float64]
    blower: NDArray[np.float64]
    sense: NDArray[np.int32]
    constraint: NDArray[np.int64]
    side: NDArray[np.int64]
    scale: NDArray[np.float64]
    n_bounds: int


def to_daqp(qp: QP) -> DaqpData:
    """Merge ``qp``'s one-sided rows into DAQP's bounds and two-sided rows (vectorised)."""
    G, h, m, n = qp.G, qp.h, qp.m, qp.n
    rows = np.arange(m)
    nonzeros = np.count_nonzero(G, axis=1)
    column = np.argmax(np.abs(G), axis=1) if m else np.zeros(0, dtype=np.int64)
    coefficient = G[rows, column] if m else np.zeros(0)
    is_bound = nonzeros == 1
    if is_bound.any():  # one simple bound per (column, side): duplicates stay general rows
        key = column * 2 + (coefficient > 0)
        candidates = np.flatnonzero(is_bound)
        _, first = np.unique(key[candidates], return_index=True)
        is_bound[:] = False
        is_bound[candidates[first]] = True
    n_bounds = n if is_bound.any() else 0
    pair = qp.rows.pair
    partner_general = (pair >= 0) & ~is_bound[np.maximum(pair, 0)]
    paired = ~is_bound & partner_general
    primary = ~is_bound & (~paired | (rows < pair))
    secondary = ~is_bound & paired & (rows > pair)
    primary_rows = np.flatnonzero(primary)
    n_general = primary_rows.size
    p = qp.p
    total = n_bounds + n_general + p
    constraint = np.zeros(m, dtype=np.int64)
    side = np.ones(m, dtype=np.int64)
    scale = np.ones(m)
    bupper = np.full(total, DAQP_INF)
    blower = np.full(total, -DAQP_INF)
    # simple bounds
    bound_rows = np.flatnonzero(is_bound)
    constraint[bound_rows] = column[bound_rows]
    upper = coefficient[bound_rows] > 0
    side[bound_rows] = np.where(upper, 1, -1)
    scale[bound_rows] = np.abs(coefficient[bound_rows])
    limit = h[bound_rows] / coefficient[bound_rows]
    bupper[column[bound_rows][upper]] = limit[upper]
    blower[column[bound_rows][~upper]] = limit[~upper]
    # general rows: each primary row is a constraint; its negated partner sets the lower bound
    constraint[primary_rows] = n_bounds + np.arange(n_general)
    bupper[n_bounds : n_bounds + n_general] = h[primary_rows]
    secondary_rows = np.flatnonzero(secondary)
    constraint[secondary_rows] = constraint[pair[secondary_rows]]
    side[secondary_rows] = -1
    blower[constraint[secondary_rows]] = -h[secondary_rows]
    sense = np.zeros(total, dtype=np.int32)
    A_rows = G[primary_rows]
    if p:
        assert qp.A is not None and qp.b is not None
        A_rows = np.vstack([A_rows, qp.A])
        bupper[n_bounds + n_general :] = qp.b
        blower[n_bounds + n_general :] = qp.b
        sense[n_bounds + n_general :] = SENSE_EQUALITY
    return DaqpData(
        np.ascontiguousarray(A_rows), bupper, blower, sense, constraint, side, scale, n_bounds
    )


def working_set_sense(data: DaqpData, active: NDArray[np.bool_]) -> NDArray[np.int32]:
    """DAQP ``sense`` flags marking the rows of ``active`` as the initial working set."""
    sense = data.sense.copy()
    rows = np.flatnonzero(active)
    lower = rows[data.side[rows] < 0]
    upper = rows[data.side[rows] > 0]
    sense[data.constraint[lower]] = SENSE_ACTIVE | SENSE_LOWER
    sense[data.constraint[upper]] = SENSE_ACTIVE  # upper wins if both sides were guessed
    return sense


def duals_from_daqp(data: DaqpData, lam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-row duals ``y >= 0`` from DAQP's signed multipliers."""
    signed = lam[data.constraint] * data.side
    return np.maximum(signed, 0.0) / data.scale


@register
class DaqpAdapter(SolverAdapter):
    """DAQP through its own Python API (``daqp.solve``)."""

    name = "daqp"
    module = "daqp"
    install_hint = "pip install daqp"
    uses_working_set = True
    default_settings: dict[str, Any] = {"primal_tol": 1e-9, "dual_tol": 1e-12}

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import daqp

        start = time.perf_counter()
        data = to_daqp(qp)
        sense = data.sense
        use_working_set = warm_start is not None and warm_start.active is not None
        if use_working_set:
            assert warm_start is not None and warm_start.active is not None
            sense = working_set_sense(data, warm_start.active)
        f = np.ascontiguousarray(qp.q)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        x, _, exitflag, info = daqp.solve(
            qp.P, f, data.A, data.bupper, data.blower, sense, **settings
        )
        if use_working_set and exitflag == EXITFLAG_OVERDETERMINED:
            use_working_set = False
            x, _, exitflag, info = daqp.solve(
                qp.P, f, data.A, data.bupper, data.blower, data.sense, **settings
            )
        solve_time = time.perf_counter() - start
        status = _STATUS.get(int(exitflag), STATUS_FAILED)
        lam = np.asarray(info.get("lam", np.zeros(data.bupper.size)), dtype=float)
        optimal = status == STATUS_OPTIMAL
        n_eq = qp.p
        return Solution(
            x=np.asarray(x, dtype=float) if optimal else None,
            y=duals_from_daqp(data, lam) if optimal else None,
            y_eq=lam[lam.size - n_eq :].copy() if optimal and n_eq else None,
            status=status,
            solver=self.name,
            iterations=int(info.get("iterations", -1)),
            setup_time=setup_time,
            solve_time=solve_time,
            warm_start_used=use_working_set,
            raw_status=int(exitflag),
        )
