r"""The dual active-set method on the range-space data, in NumPy (the reference).

The compiled method is ``tmpc/qp/dual_active_set.hpp`` (run by the range-space kernel
inside one call); this module computes the same iterations with dense NumPy solves, for
the kernel's NumPy backend and for the tests.

With :math:`λ \ge 0` the multipliers of the rows, the KKT conditions of the QP
:math:`\min \tfrac12 z^\top P z + q^\top z` s.t. :math:`Gz \le h` are the linear
complementarity problem

.. math::

    s = s_u + S λ \ge 0, \qquad λ \ge 0, \qquad s^\top λ = 0,
    \qquad S = G P^{-1} G^\top,\; s_u = h - G z_u,

and :math:`z = z_u - P^{-1} G^\top λ`. The method (Goldfarb and Idnani's dual method,
in the range space) keeps a working set :math:`W` with :math:`s_W = 0` and
:math:`λ_W \ge 0`. From any starting set it first keeps the independent rows and drops
those with a negative multiplier until none is left (the empty set always qualifies).
Then, while a row :math:`p \notin W` has :math:`s_p < 0`, it raises :math:`λ_p` along

.. math::

    dλ_W = -v, \quad v = S_{WW}^{-1} S_{Wp}, \qquad
    ds_p = S_{pp} - S_{pW} v \;(\ge 0),

by the full step :math:`t_f = -s_p / ds_p` (then :math:`p` joins :math:`W`) or the
partial step :math:`t_d = \min_{v_a > 0} λ_a / v_a` (then that row leaves and :math:`p`
is tried again), whichever is shorter. When :math:`ds_p = 0` and no multiplier limits
the step, :math:`r` with :math:`r_p = 1`, :math:`r_W = -v` is a Farkas ray:
:math:`r \ge 0`, :math:`G^\top r = 0`, :math:`h^\top r = s_p < 0`, and the QP is
infeasible. Each full step raises the dual objective; after two steps of length zero
in a row the entering row is the first violated one (Bland's rule), which cannot cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tmpc.qp.range_space_data import Failure

__all__ = ["ActiveSetAnswer", "dual_active_set", "farkas_evidence"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ActiveSetAnswer:
    """What :func:`dual_active_set` ends with.

    Attributes
    ----------
    code:
        The iterations (rows added or dropped, ``>= 0``) or a
        :class:`~tmpc.qp.range_space_data.Failure` (``INFEASIBLE``, ``ITERATION_CAP``,
        ``NUMERICAL``).
    working:
        ``(m,)`` the final working set.
    multipliers:
        ``(m,)`` λ (zero outside ``working``).
    ray:
        ``(m,)`` the Farkas ray when ``code`` is ``INFEASIBLE``, else zeros.
    """

    code: int
    working: BoolArray
    multipliers: FloatArray
    ray: FloatArray


def _independent(S: FloatArray, rows: list[int], pivot: float, limit: int) -> list[int]:
    """The rows kept in order when each must add a Cholesky pivot above ``pivot · S_ii``."""
    kept: list[int] = []
    for i in rows:
        if len(kept) == limit:
            break
        if _schur(S, kept, i) > pivot * S[i, i]:
            kept.append(i)
    return kept


def _schur(S: FloatArray, W: list[int], p: int) -> float:
    if not W:
        return float(S[p, p])
    v = np.linalg.solve(S[np.ix_(W, W)], S[W, p])
    return float(S[p, p] - S[p, W] @ v)


def _start(S: FloatArray, su: FloatArray, start: BoolArray, pivot: float, n: int) -> list[int]:
    """The starting W: independent rows of ``start``, negative multipliers dropped."""
    W = _independent(S, [int(i) for i in np.flatnonzero(start)], pivot, n)
    while W:
        lam = np.linalg.solve(S[np.ix_(W, W)], -su[W])
        if np.all(lam >= 0.0):
            break
        W = _independent(S, [i for i, value in zip(W, lam, strict=True) if value >= 0.0], pivot, n)
    return W


def dual_active_set(
    S: FloatArray,
    su: FloatArray,
    start: BoolArray,
    n: int,
    *,
    tolerance: float,
    pivot: float,
    max_iterations: int,
) -> ActiveSetAnswer:
    """The optimum's working set and multipliers from the starting rows ``start``.

    ``S`` is the ``(m, m)`` range-space matrix, ``su`` the unconstrained slacks
    ``s_u(θ)``, ``n`` the number of variables (the most rows ``W`` can hold), ``tolerance``
    how negative a slack must be to enter, ``pivot`` the relative Cholesky pivot below which
    a row is dependent. See the module docstring for the method.
    """
    m = su.size
    start = np.asarray(start, dtype=bool)
    W = _start(S, su, start, pivot, n)
    lam = np.zeros(m)
    if W:
        lam[W] = np.linalg.solve(S[np.ix_(W, W)], -su[W])
    slack = su + S[:, W] @ lam[W]
    slack[W] = 0.0
    iterations, degenerate, entering = int(start.sum()) - len(W), 0, -1  # drops count
    while True:
        if entering < 0:
            outside = np.ones(m, dtype=bool)
            outside[W] = False
            violated = np.flatnonzero(outside & (slack < -tolerance))
            if violated.size == 0:
                working = np.zeros(m, dtype=bool)
                working[W] = True
                return ActiveSetAnswer(iterations, working, lam, np.zeros(m))
            entering = int(violated[0] if degenerate >= 2 else violated[np.argmin(slack[violated])])
        iterations += 1
        if iterations > max_iterations:
            return ActiveSetAnswer(Failure.ITERATION_CAP, _mask(W, m), lam, np.zeros(m))
        p = entering
        v = np.linalg.solve(S[np.ix_(W, W)], S[W, p]) if W else np.zeros(0)
        schur = float(S[p, p] - S[p, W] @ v) if W else float(S[p, p])
        dependent = not schur > pivot * S[p, p]
        full = np.inf if dependent else -slack[p] / schur
        ratios = [(lam[W[a]] / v[a], W[a], a) for a in range(len(W)) if v[a] > 0.0]
        partial, _, block = min(ratios) if ratios else (np.inf, -1, -1)
        if dependent and block < 0:
            ray = np.zeros(m)
            ray[p] = 1.0
            ray[W] = -v
            return ActiveSetAnswer(Failure.INFEASIBLE, _mask(W, m), lam, ray)
        t = min(full, partial)
        if not np.isfinite(t):
            return ActiveSetAnswer(Failure.NUMERICAL, _mask(W, m), lam, np.zeros(m))
        degenerate = degenerate + 1 if t <= 0.0 else 0
        if t > 0.0:
            lam[W] = np.maximum(lam[W] - t * v, 0.0)
            lam[p] += t
            slack += t * (S[:, p] - S[:, W] @ v)
        if full <= partial:
            W.append(p)
            entering = -1
        else:
            lam[W[block]] = 0.0
            del W[block]
        slack[W] = 0.0


def _mask(W: list[int], m: int) -> BoolArray:
    mask = np.zeros(m, dtype=bool)
    mask[W] = True
    return mask


def farkas_evidence(G: FloatArray, h: FloatArray, ray: FloatArray, reach: float) -> str | None:
    """A sentence proving ``G z <= h`` infeasible for every ``|z|_1 <= reach`` from ``ray``,
    or ``None`` when the ray does not prove it.

    For ``r >= 0``, any feasible z has ``rᵀ(h - G z) >= 0``, i.e. ``(Gᵀr)ᵀ z <= hᵀr``;
    with ``hᵀr < 0`` this needs ``|z|_1 >= -hᵀr / |Gᵀr|_inf``. The ray proves
    infeasibility when that bound exceeds ``reach`` (e.g. a multiple of every z the
    QP's own bounds allow).
    """
    r = np.asarray(ray, dtype=float)
    if r.shape != h.shape or not np.all(np.isfinite(r)) or not r.max() > 0:
        return None
    r = np.maximum(r, 0.0) / r.max()
    value, residual = float(h @ r), float(np.abs(G.T @ r).max())
    if not value < 0 or not -value > reach * residual:
        return None
    rows = np.flatnonzero(r > 0)
    bound = -value / max(residual, 1e-300)
    shown = ", ".join(str(i) for i in rows[:8]) + (", ..." if rows.size > 8 else "")
    return (
        f"the rows {shown} weighted by r >= 0 give hᵀr = {value:.3g} < 0 and "
        f"|Gᵀr|_inf = {residual:.1e}, so every z within |z|_1 < {bound:.1e} "
        "violates one of them (a Farkas certificate)"
    )
