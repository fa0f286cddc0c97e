"""tmpc's one-sided rows merged back into the two-sided form most backends take.

Many backends (DAQP, qpOASES, HiGHS, ProxQP, PIQP) accept simple bounds
``lb <= x <= ub`` and two-sided rows ``l <= C x <= u``. Handing them that
form, rather than twice as many one-sided rows, is what an expert user does,
so every benchmark compares against each backend at its best:

* a row with a single non-zero ``a`` at column ``i`` becomes a simple bound on
  ``x[i]`` (upper when ``a > 0``, lower otherwise), scaled by ``1/|a|``;
* two rows ``g`` and ``-g`` (a two-sided limit, see ``RowMetadata.pair``)
  become one general constraint with both bounds;
* any other row is a general constraint with lower bound ``-inf``.

Multipliers come back signed per two-sided constraint (``> 0`` when the upper
side is active, ``< 0`` for the lower side, the DAQP convention; adapters of
backends with the opposite sign flip it) and :meth:`TwoSidedForm.row_duals`
maps them to one ``y >= 0`` per one-sided row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tmpc.kernels import compiled
from tmpc.qp import QP, RowMetadata

__all__ = ["RowLayout", "TwoSidedForm", "row_layout", "to_two_sided"]


@dataclass(frozen=True)
class TwoSidedForm:
    """A QP's inequality rows as simple bounds and two-sided general rows.

    Attributes
    ----------
    lb, ub:
        ``(n,)`` simple bounds (``±inf`` where a variable has none), or
        ``(0,)`` when the QP has no single-variable row.
    C:
        ``(n_general, n)`` general rows.
    l, u:
        ``(n_general,)`` their lower and upper limits (``-inf`` allowed in ``l``).
    constraint:
        ``(m,)`` index of the constraint each one-sided row maps to: ``0..n-1``
        for simple bounds (when ``lb`` is not empty), then ``n_bounds + j`` for
        general row ``j``.
    side:
        ``(m,)`` ``+1`` when the row is its constraint's upper side, ``-1`` lower.
    scale:
        ``(m,)`` positive factor with ``row = side * scale * constraint row``.
    """

    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    C: NDArray[np.float64]
    l: NDArray[np.float64]  # noqa: E741
    u: NDArray[np.float64]
    constraint: NDArray[np.int64]
    side: NDArray[np.int64]
    scale: NDArray[np.float64]

    @property
    def n_bounds(self) -> int:
        """Number of simple-bound entries (0 or n)."""
        return int(self.lb.size)

    @property
    def n_general(self) -> int:
        """Number of two-sided general rows."""
        return int(self.C.shape[0])

    def row_duals(self, signed: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-row duals ``y >= 0`` from signed multipliers of the constraints.

        ``signed`` has one entry per constraint (bounds first, then general
        rows), positive when the upper side binds.
        """
        if self.constraint.size == 0:
            return np.zeros(0)
        return np.maximum(signed[self.constraint] * self.side, 0.0) / self.scale

    def working_set(self, active: NDArray[np.bool_]) -> NDArray[np.int8]:
        """Per constraint: ``+1`` upper side guessed active, ``-1`` lower, ``0`` inactive.

        When both sides of one constraint are guessed active, the upper wins.
        """
        status = np.zeros(self.n_bounds + self.n_general, dtype=np.int8)
        rows = np.flatnonzero(active)
        lower = rows[self.side[rows] < 0]
        upper = rows[self.side[rows] > 0]
        status[self.constraint[lower]] = -1
        status[self.constraint[upper]] = 1
        return status


@dataclass(frozen=True)
class RowLayout:
    """Where each one-sided row goes in the two-sided form; depends on the rows only.

    Attributes
    ----------
    n_bounds:
        ``n`` when some row is a simple bound, else 0.
    bound_rows, bound_columns, bound_coefficients, bound_upper:
        Simple-bound rows, the variable each limits, its coefficient, and whether
        it is an upper bound.
    primary_rows:
        Rows that become general two-sided rows (their ``h`` is the upper limit).
    secondary_rows:
        Negated partners of primary rows (their ``-h`` is the lower limit).
    secondary_slot:
        For each secondary row, the index of its primary's general row.
    constraint, side, scale:
        As in :class:`TwoSidedForm`.
    """

    n_bounds: int
    bound_rows: NDArray[np.int64]
    bound_columns: NDArray[np.int64]
    bound_coefficients: NDArray[np.float64]
    bound_upper: NDArray[np.bool_]
    primary_rows: NDArray[np.int64]
    secondary_rows: NDArray[np.int64]
    secondary_slot: NDArray[np.int64]
    constraint: NDArray[np.int64]
    side: NDArray[np.int64]
    scale: NDArray[np.float64]


def row_layout(rows: RowMetadata, n: int) -> RowLayout:
    """The :class:`RowLayout` of rows whose ``bound_column`` is known (compiled kernel)."""
    assert rows.bound_column is not None and rows.bound_coefficient is not None
    kernels = compiled()
    if kernels is None:
        return row_layout_numpy(rows, n)
    return RowLayout(*kernels.row_layout(rows.bound_column, rows.bound_coefficient, rows.pair, n))


def row_layout_numpy(rows: RowMetadata, n: int) -> RowLayout:
    """:func:`row_layout` in NumPy (the reference of the C++ kernel)."""
    assert rows.bound_column is not None and rows.bound_coefficient is not None
    m = rows.m
    index = np.arange(m)
    column, coefficient, pair = rows.bound_column, rows.bound_coefficient, rows.pair
    is_bound = column >= 0
    paired = ~is_bound & (pair >= 0)
    if paired.any():  # a pair of general rows: both must be general (they are ±the same row)
        paired &= ~is_bound[np.maximum(pair, 0)]
    primary_rows = np.flatnonzero(~is_bound & (~paired | (index < pair)))
    secondary_rows = np.flatnonzero(paired & (index > pair))
    n_bounds = n if is_bound.any() else 0
    bound_rows = np.flatnonzero(is_bound)
    constraint = np.empty(m, dtype=np.int64)
    side = np.ones(m, dtype=np.int64)
    scale = np.ones(m)
    bound_upper = coefficient[bound_rows] > 0
    constraint[bound_rows] = column[bound_rows]
    side[bound_rows] = np.where(bound_upper, 1, -1)
    scale[bound_rows] = np.abs(coefficient[bound_rows])
    constraint[primary_rows] = n_bounds + np.arange(primary_rows.size)
    constraint[secondary_rows] = constraint[pair[secondary_rows]]
    side[secondary_rows] = -1
    return RowLayout(
        n_bounds,
        bound_rows,
        column[bound_rows],
        coefficient[bound_rows],
        bound_upper,
        primary_rows,
        secondary_rows,
        constraint[secondary_rows] - n_bounds,
        constraint,
        side,
        scale,
    )


#: Layouts of recently seen row metadata (the full QP of a ParametricQP shares its
#: RowMetadata object across instances, so its layout is computed once).
_LAYOUTS: dict[int, tuple[RowMetadata, RowLayout]] = {}


def _layout(qp: QP) -> RowLayout:
    rows = qp.rows
    cached = _LAYOUTS.get(id(rows))
    if cached is not None and cached[0] is rows:
        return cached[1]
    if rows.bound_column is None:
        rows = rows.with_structure(qp.G)
    layout = row_layout(rows, qp.n)
    if len(_LAYOUTS) > 64:
        _LAYOUTS.clear()
    _LAYOUTS[id(qp.rows)] = (qp.rows, layout)
    return layout


def to_two_sided(qp: QP) -> TwoSidedForm:
    """Merge ``qp``'s one-sided inequality rows into bounds and two-sided rows.

    The row layout depends only on ``qp.rows`` (cached per metadata object);
    per call only the limits are gathered from ``h`` and the general rows from ``G``.
    """
    layout = _layout(qp)
    h = qp.h
    lb = np.full(layout.n_bounds, -np.inf)
    ub = np.full(layout.n_bounds, np.inf)
    if layout.bound_rows.size:
        limit = h[layout.bound_rows] / layout.bound_coefficients
        upper = layout.bound_upper
        ub[layout.bound_columns[upper]] = limit[upper]
        lb[layout.bound_columns[~upper]] = limit[~upper]
    u = h[layout.primary_rows]
    l = np.full(u.size, -np.inf)  # noqa: E741
    l[layout.secondary_slot] = -h[layout.secondary_rows]
    return TwoSidedForm(
        lb, ub, qp.G[layout.primary_rows], l, u, layout.constraint, layout.side, layout.scale
    )
