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

from tmpc.qp import QP

__all__ = ["TwoSidedForm", "to_two_sided"]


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


def to_two_sided(qp: QP) -> TwoSidedForm:
    """Merge ``qp``'s one-sided inequality rows into bounds and two-sided rows (vectorised)."""
    G, h, m, n = qp.G, qp.h, qp.m, qp.n
    rows = np.arange(m)
    column = np.argmax(np.abs(G), axis=1) if m else np.zeros(0, dtype=np.int64)
    coefficient = G[rows, column] if m else np.zeros(0)
    is_bound = np.count_nonzero(G, axis=1) == 1
    if is_bound.any():  # one simple bound per (column, side): duplicates stay general rows
        key = column * 2 + (coefficient > 0)
        candidates = np.flatnonzero(is_bound)
        _, first = np.unique(key[candidates], return_index=True)
        is_bound[:] = False
        is_bound[candidates[first]] = True
    n_bounds = n if is_bound.any() else 0
    pair = qp.rows.pair
    paired = ~is_bound & (pair >= 0) & ~is_bound[np.maximum(pair, 0)]
    primary_rows = np.flatnonzero(~is_bound & (~paired | (rows < pair)))
    secondary_rows = np.flatnonzero(paired & (rows > pair))
    constraint = np.zeros(m, dtype=np.int64)
    side = np.ones(m, dtype=np.int64)
    scale = np.ones(m)
    lb = np.full(n_bounds, -np.inf)
    ub = np.full(n_bounds, np.inf)
    bound_rows = np.flatnonzero(is_bound)
    constraint[bound_rows] = column[bound_rows]
    upper = coefficient[bound_rows] > 0
    side[bound_rows] = np.where(upper, 1, -1)
    scale[bound_rows] = np.abs(coefficient[bound_rows])
    limit = h[bound_rows] / coefficient[bound_rows]
    ub[column[bound_rows][upper]] = limit[upper]
    lb[column[bound_rows][~upper]] = limit[~upper]
    n_general = primary_rows.size
    constraint[primary_rows] = n_bounds + np.arange(n_general)
    u = h[primary_rows].copy()
    l = np.full(n_general, -np.inf)  # noqa: E741
    constraint[secondary_rows] = constraint[pair[secondary_rows]]
    side[secondary_rows] = -1
    l[constraint[secondary_rows] - n_bounds] = -h[secondary_rows]
    return TwoSidedForm(
        lb, ub, np.ascontiguousarray(G[primary_rows]), l, u, constraint, side, scale
    )
