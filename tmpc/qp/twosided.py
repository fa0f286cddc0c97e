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

from tmpc.qp.kernels import compiled
from tmpc.qp.program import QP
from tmpc.qp.rows import bound_structure

__all__ = ["TwoSidedForm", "to_two_sided", "to_two_sided_numpy"]


@dataclass(frozen=True)
class TwoSidedForm:
    """A QP's inequality rows as simple bounds and two-sided general rows.

    Attributes
    ----------
    upper, lower:
        ``(n_bounds + n_general,)`` limits in the order DAQP, qpOASES and HiGHS
        take them: the simple bounds of every variable first (``±inf`` where a
        variable has none; none at all when the QP has no single-variable
        row), then one entry per general row.
    C:
        ``(n_general, n)`` general rows.
    constraint:
        ``(m,)`` index of the constraint each one-sided row maps to: ``0..n-1``
        for simple bounds (when there are any), then ``n_bounds + j`` for
        general row ``j``.
    side:
        ``(m,)`` ``+1`` when the row is its constraint's upper side, ``-1`` lower.
    scale:
        ``(m,)`` positive factor with ``row = side * scale * constraint row``.
    n_bounds:
        Number of simple-bound entries (0 or n).
    """

    upper: NDArray[np.float64]
    lower: NDArray[np.float64]
    C: NDArray[np.float64]
    constraint: NDArray[np.int64]
    side: NDArray[np.int64]
    scale: NDArray[np.float64]
    n_bounds: int

    @classmethod
    def from_parts(
        cls,
        lb: NDArray[np.float64],
        ub: NDArray[np.float64],
        C: NDArray[np.float64],
        l: NDArray[np.float64],  # noqa: E741
        u: NDArray[np.float64],
        constraint: NDArray[np.int64],
        side: NDArray[np.int64],
        scale: NDArray[np.float64],
    ) -> TwoSidedForm:
        """A form from separate bound and general-row limits."""
        upper = np.concatenate([ub, u])
        lower = np.concatenate([lb, l])
        return cls(upper, lower, C, constraint, side, scale, int(np.size(lb)))

    @property
    def n_general(self) -> int:
        """Number of two-sided general rows."""
        return int(self.C.shape[0])

    @property
    def ub(self) -> NDArray[np.float64]:
        """``(n_bounds,)`` upper simple bounds."""
        return self.upper[: self.n_bounds]

    @property
    def lb(self) -> NDArray[np.float64]:
        """``(n_bounds,)`` lower simple bounds."""
        return self.lower[: self.n_bounds]

    @property
    def u(self) -> NDArray[np.float64]:
        """``(n_general,)`` upper limits of the general rows."""
        return self.upper[self.n_bounds :]

    @property
    def l(self) -> NDArray[np.float64]:  # noqa: E743
        """``(n_general,)`` lower limits of the general rows (``-inf`` allowed)."""
        return self.lower[self.n_bounds :]

    def row_duals(self, signed: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-row duals ``y >= 0`` from signed multipliers of the constraints.

        ``signed`` has one entry per constraint (bounds first, then general
        rows), positive when the upper side binds.
        """
        kernels = compiled()
        if kernels is not None:
            return kernels.row_duals(signed, self.constraint, self.side, self.scale)
        if self.constraint.size == 0:
            return np.zeros(0)
        return np.maximum(signed[self.constraint] * self.side, 0.0) / self.scale

    def working_set(self, active: NDArray[np.bool_]) -> NDArray[np.int8]:
        """Per constraint: ``+1`` upper side guessed active, ``-1`` lower, ``0`` inactive.

        When both sides of one constraint are guessed active, the upper wins.
        """
        size = self.n_bounds + self.n_general
        kernels = compiled()
        if kernels is not None:
            return kernels.working_set(active, self.constraint, self.side, size)
        status = np.zeros(size, dtype=np.int8)
        rows = np.flatnonzero(active)
        lower = rows[self.side[rows] < 0]
        upper = rows[self.side[rows] > 0]
        status[self.constraint[lower]] = -1
        status[self.constraint[upper]] = 1
        return status


def to_two_sided(qp: QP) -> TwoSidedForm:
    """Merge ``qp``'s one-sided inequality rows into bounds and two-sided rows.

    One pass of the compiled kernel over the rows (their simple-bound columns
    and pairs come with ``qp.rows``), then the general rows are gathered from
    ``G``; :func:`to_two_sided_numpy` is the reference implementation.
    """
    kernels = compiled()
    if kernels is None:
        return to_two_sided_numpy(qp)
    rows = qp.rows
    column, coefficient = rows.bound_column, rows.bound_coefficient
    if column is None or coefficient is None:
        column, coefficient = bound_structure(qp.G)
    n_bounds, upper, lower, primary, constraint, side, scale = kernels.two_sided(
        qp.h, column, coefficient, rows.pair, qp.n, np.inf
    )
    return TwoSidedForm(upper, lower, qp.G[primary], constraint, side, scale, n_bounds)


def to_two_sided_numpy(qp: QP) -> TwoSidedForm:
    """:func:`to_two_sided` in NumPy (the reference of the C++ kernel)."""
    m, n, h = qp.m, qp.n, qp.h
    rows = qp.rows
    column, coefficient = rows.bound_column, rows.bound_coefficient
    if column is None or coefficient is None:
        column, coefficient = bound_structure(qp.G)
    pair = rows.pair
    index = np.arange(m)
    is_bound = column >= 0
    paired = ~is_bound & (pair >= 0)
    if paired.any():  # a pair of general rows: both must be general (they are ±the same row)
        paired &= ~is_bound[np.maximum(pair, 0)]
    primary = np.flatnonzero(~is_bound & (~paired | (index < pair)))
    secondary = np.flatnonzero(paired & (index > pair))
    n_bounds = n if is_bound.any() else 0
    size = n_bounds + primary.size
    upper, lower = np.full(size, np.inf), np.full(size, -np.inf)
    constraint = np.empty(m, dtype=np.int64)
    side = np.ones(m, dtype=np.int64)
    scale = np.ones(m)
    bound_rows = np.flatnonzero(is_bound)
    a = coefficient[bound_rows]
    limit = h[bound_rows] / a
    constraint[bound_rows] = column[bound_rows]
    side[bound_rows] = np.where(a > 0, 1, -1)
    scale[bound_rows] = np.abs(a)
    upper[column[bound_rows][a > 0]] = limit[a > 0]
    lower[column[bound_rows][a < 0]] = limit[a < 0]
    constraint[primary] = n_bounds + np.arange(primary.size)
    upper[n_bounds:] = h[primary]
    constraint[secondary] = constraint[pair[secondary]]
    side[secondary] = -1
    lower[constraint[secondary]] = -h[secondary]
    return TwoSidedForm(upper, lower, qp.G[primary], constraint, side, scale, n_bounds)
