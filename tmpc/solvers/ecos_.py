r"""ECOS (conic interior point), with tmpc's own QP → SOCP reformulation.

ECOS solves ``min cᵀv`` s.t. ``A v = b``, ``h - G v ∈ K`` with ``K`` a product
of the non-negative orthant and second-order cones. A QP becomes such a
problem through a factor ``F`` of the Hessian, ``P = FᵀF`` (``Lᵀ`` of a
Cholesky factor when ``P`` is positive definite, otherwise
``diag(√λ) Vᵀ`` over its positive eigenvalues, so a singular ``P`` works too).
Write ``q = Fᵀw + q⊥`` (``w`` least squares, ``q⊥`` in the null space of
``P``); then ``½xᵀPx + qᵀx = ½‖Fx + w‖² + q⊥ᵀx - ½‖w‖²``.

* ``q⊥ = 0`` (always when ``P`` is definite): the QP has the minimiser of
  ``‖Fx + w‖``, one second-order cone of size ``rank(P) + 1``::

      min s  s.t.  ‖F x + w‖ ≤ s,  G x ≤ h,  A x = b.

  The norm problem's multipliers are the QP's divided by ``s* = ‖Fx* + w‖``
  (compare the two Lagrangians' stationarity in ``x``), so the adapter
  multiplies them by ``s*``.
* otherwise the epigraph of the square, a rotated cone written as an
  ordinary one through ``(t + ½)² - (t - ½)² = 2t``::

      min t + q⊥ᵀx  s.t.  ‖(F x + w, t - ½)‖ ≤ t + ½,  G x ≤ h,  A x = b,

  whose multipliers are the QP's.

Centring by ``w`` matters: on qpbenchmark's WHLIPBAL problems the plain
``min t + qᵀx, ½‖Fx‖² ≤ t`` form certifies 30 of 62 conformance problems at
the default profile, the centred epigraph 54, the norm form 62 (measured with
ECOS 2.0.14 at its default tolerances, 1e-8).

Duals: ECOS's optimality conditions read ``c + Aᵀy + Gᵀz = 0``, ``z ∈ K``;
the orthant part of ``z`` multiplies the rows ``G x <= h`` (tmpc's ``y >= 0``
after the scaling above) and ``y`` is ``y_eq`` with tmpc's sign.

ECOS has no warm start at all (the Python ``ecos.solve`` takes none):
``uses_primal_start`` is false. Exit flag 10 (optimal within the reduced
"inaccurate" tolerances) is reported as optimal and left to certification.

Limits: ECOS has no wall-time limit; ``max_iters`` (interior-point iterations)
alone bounds a call, reported ``"max_iter"`` (exit flag -1); the ``time_limit``
setting is accepted but has nothing to stop.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import NDArray

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, WarmStart
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map

#: Eigenvalues below this times the largest are treated as zero in ``F``.
RANK_TOLERANCE = 1e-12
#: ``q⊥`` below this (relative to ``|q|``) counts as zero: the norm form applies.
NULL_TOLERANCE = 1e-12
_STATUS = status_map(optimal=(0, 10), infeasible=(1, 11), unbounded=(2, 12), max_iter=(-1,))
#: The keywords of ``ecos.solve`` for continuous problems (``verbose`` is the adapter's).
ECOS_OPTIONS = (
    "feastol", "abstol", "reltol", "feastol_inacc", "abstol_inacc", "reltol_inacc",
    "max_iters", "nitref",
)  # fmt: skip


def hessian_factor(
    P: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(F, w, q⊥)`` with ``FᵀF = P`` and ``q = Fᵀw + q⊥``, ``P q⊥ = 0``.

    Only the block of rows/columns of ``P`` that are not identically zero is
    factored (MPC Hessians often leave slack or force variables uncosted).
    """
    n = P.shape[0]
    support = np.flatnonzero(np.any(P != 0.0, axis=0))
    q_perp = q.copy()
    if support.size == 0:
        return np.zeros((0, n)), np.zeros(0), q_perp
    block = P[np.ix_(support, support)]
    q_block = q[support]
    try:
        L = scipy.linalg.cholesky(block, lower=True, check_finite=False)
        factor = L.T
        w = scipy.linalg.solve_triangular(L, q_block, lower=True, check_finite=False)
        q_perp[support] = 0.0
    except np.linalg.LinAlgError:
        values, vectors = np.linalg.eigh(block)
        keep = values > RANK_TOLERANCE * max(float(values[-1]), 0.0)
        root = np.sqrt(values[keep])
        projection = vectors[:, keep].T @ q_block
        factor = root[:, None] * vectors[:, keep].T
        w = projection / root
        q_perp[support] = q_block - vectors[:, keep] @ projection
    F = np.zeros((factor.shape[0], n))
    F[:, support] = factor
    return F, w, q_perp


def socp_data(
    qp: QP,
) -> tuple[NDArray[np.float64], sp.csc_matrix, NDArray[np.float64], dict[str, Any], bool]:
    """``(c, G, h, dims, norm_form)`` of the SOCP over ``v = (x, s)`` (module docstring)."""
    n, m = qp.n, qp.m
    F, w, q_perp = hessian_factor(qp.P, qp.q)
    rank = F.shape[0]
    norm_form = float(np.abs(q_perp).max(initial=0.0)) <= NULL_TOLERANCE * max(
        float(np.abs(qp.q).max(initial=0.0)), 1.0
    )
    c = np.append(np.zeros(n) if norm_form else q_perp, 1.0)
    if norm_form:  # s >= ||F x + w||: cone rows (s, F x + w)
        head = sp.csc_matrix(([-1.0], ([0], [n])), shape=(1, n + 1))
        head_h = np.zeros(1)
    else:  # t + 1/2 >= ||(F x + w, t - 1/2)||: cone rows (t + 1/2, t - 1/2, F x + w)
        head = sp.csc_matrix(([-1.0, -1.0], ([0, 1], [n, n])), shape=(2, n + 1))
        head_h = np.array([0.5, -0.5])
    blocks = [
        sp.hstack([sp.csc_matrix(qp.G), sp.csc_matrix((m, 1))]),
        head,
        sp.hstack([sp.csc_matrix(-F), sp.csc_matrix((rank, 1))]),
    ]
    G = sp.vstack(blocks, format="csc")
    h = np.concatenate([qp.h, head_h, w])
    return c, G, h, {"l": m, "q": [rank + head_h.size], "e": 0}, norm_form


@register
class EcosAdapter(
    SolverAdapter,
    name="ecos",
    # ECOS's defaults (1e-8) leave the tiny fixtures' stationarity at ~1e-5
    # in the norm form; 1e-10 certifies them and the 62 conformance problems
    # (median 13 iterations against 11.5).
    default_settings={"feastol": 1e-10, "abstol": 1e-10, "reltol": 1e-10, "max_iters": 100},
):
    """ECOS on tmpc's second-order-cone form of the QP."""

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """``ecos.solve`` on the SOCP of :func:`socp_data`; norm-form duals rescaled by ``s*``."""
        import ecos

        with timer.setup:
            c, G, h, dims, norm_form = socp_data(qp)
            equality: tuple[Any, ...] = ()
            if qp.A is not None:
                A = sp.hstack([sp.csc_matrix(qp.A), sp.csc_matrix((qp.p, 1))], format="csc")
                equality = (A, qp.b)
        with timer.solve:
            try:
                result = ecos.solve(c, G, h, dims, *equality, verbose=False, **settings)
            except (ValueError, TypeError, ArithmeticError) as error:
                return RawAnswer.from_error(error)
        info = result["info"]
        flag = int(info["exitFlag"])
        status = _STATUS.get(flag, STATUS_FAILED)
        answer = RawAnswer(
            status, f"{flag}: {info.get('infostring', '')}", int(info.get("iter", -1))
        )
        if status == STATUS_OPTIMAL:
            # norm form: the QP's multipliers are the norm problem's times s* = ||F x* + w||
            scale = float(result["x"][qp.n]) if norm_form else 1.0
            answer.x = np.asarray(result["x"][: qp.n], dtype=float)
            answer.y = scale * np.asarray(result["z"][: qp.m], dtype=float)
            answer.y_eq = scale * np.asarray(result["y"], dtype=float) if qp.p else None
        return answer

    @classmethod
    def backend_options(cls) -> tuple[str, ...]:
        """The keywords of ``ecos.solve`` (:data:`ECOS_OPTIONS`)."""
        return ECOS_OPTIONS
