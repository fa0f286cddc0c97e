r"""Exact vertex answers from interior-point ones: active-set polishing.

An interior-point or ADMM answer can pass :func:`tmpc.qp.certificate.certify` with small
non-zero slacks on rows whose duals are clearly positive (``y_i s_i`` within
the complementarity tolerance): the slack rule ``s_i <= tolerances.active``
would then call an active row inactive, and a dataset's labels would depend on
which solver answered. :func:`polish` removes that ambiguity: starting from the
rows the answer suggests, :math:`W = \{i: s_i \le \text{active}\} \cup
\{i: y_i > \text{strong}\}`, it solves the equality-constrained QP on ``W``
from its KKT system (least squares, so dependent rows are fine)

.. math::

    \begin{bmatrix} P & G_W^\top & A^\top \\ G_W & 0 & 0 \\ A & 0 & 0 \end{bmatrix}
    \begin{bmatrix} z \\ y_W \\ y_{eq} \end{bmatrix}
    = \begin{bmatrix} -q \\ h_W \\ b \end{bmatrix},

and corrects ``W`` like a primal-dual active-set method (add the rows the
point violates, drop the row with the most negative multiplier) until the
point certifies, at most ``max_iterations`` times. The result has exact zero
slack on its active rows, as an active-set solver's answer does.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dtrtrs

from tmpc.qp.certificate import PROFILES, Certificate, Tolerances, certify
from tmpc.qp.program import QP

if TYPE_CHECKING:
    from tmpc.qp.solution import Solution

__all__ = [
    "CholeskyKKT",
    "ambiguous_rows",
    "exact_vertex",
    "kkt_point",
    "polish",
    "polish_working_set",
    "vertex_candidates",
]

#: Slack (relative to ``1 + |h_i|``) under which a row counts as tight when guessing the
#: active set of an ε-optimal answer, and the looser one of the last candidate.
TIGHT_SLACK = 1e-6
LOOSE_SLACK = 1e-4
#: Dual (relative to ``max(1, |y|)``) above which a row counts as priced.
PRICED_DUAL = 1e-6


def ambiguous_rows(certificate: Certificate) -> NDArray[np.bool_]:
    """Rows with a dual above ``tolerances.strong`` whose slack exceeds ``tolerances.active``."""
    return (certificate.y > certificate.tolerances.strong) & ~certificate.active


def kkt_point(
    qp: QP, rows: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """``(z, y, y_eq)`` of the KKT system with the inequality ``rows`` held as equalities."""
    n, k = qp.n, rows.size
    A = qp.A if qp.A is not None else np.zeros((0, n))
    b = qp.b if qp.b is not None else np.zeros(0)
    constraints = np.vstack([qp.G[rows], A])
    size = constraints.shape[0]
    kkt = np.block([[qp.P, constraints.T], [constraints, np.zeros((size, size))]])
    answer = np.linalg.lstsq(kkt, np.concatenate([-qp.q, qp.h[rows], b]), rcond=None)[0]
    y = np.zeros(qp.m)
    y[rows] = answer[n : n + k]
    return answer[:n], y, (answer[n + k :] if qp.A is not None else None)


def polish(qp: QP, solution: Solution, max_iterations: int = 10) -> Solution | None:
    """The exact answer on the active set ``solution`` suggests, when its labels are ambiguous.

    Returns ``None`` when ``solution`` has no :func:`ambiguous_rows` (nothing
    to do) or when no corrected working set certifies within
    ``max_iterations``; otherwise a copy of ``solution`` with the polished
    ``x``, ``y``, ``y_eq``, certificate, and ``"; polished"`` appended to
    ``raw_status``.
    """
    certificate = solution.certificate
    assert certificate is not None
    if not ambiguous_rows(certificate).any():
        return None
    tol = certificate.tolerances
    working = certificate.active | (certificate.y > tol.strong)
    polished = polish_working_set(qp, working, tol, max_iterations)
    if polished is None:
        return None
    z, y, y_eq, polished_certificate = polished
    return dataclasses.replace(
        solution,
        x=z,
        y=y,
        y_eq=y_eq,
        certificate=polished_certificate,
        raw_status=f"{solution.raw_status}; polished",
    )


class CholeskyKKT:
    r"""KKT points for varying working sets of QPs sharing one positive definite ``P``.

    With ``P = LLᵀ`` factored once, the working rows ``E`` (and ``A``) give
    ``W = L⁻¹Eᵀ``; the multipliers solve ``WᵀW λ = -(e + Wᵀ L⁻¹ q)`` (a small
    Cholesky) and ``z = -L⁻ᵀ(L⁻¹q + Wλ)``. Per working set this costs two
    triangular solves with ``k`` right-hand sides and a ``k × k`` Cholesky, not
    a factorisation of the whole KKT matrix. Dependent or nearly dependent
    rows (a small pivot of ``WᵀW``) return ``None``: the caller falls back to
    :func:`kkt_point`'s least squares.

    Parameters
    ----------
    P:
        ``(n, n)`` positive definite Hessian.
    """

    def __init__(self, P: NDArray[np.float64]) -> None:
        self.L = np.linalg.cholesky(P)

    @classmethod
    def maybe(cls, P: NDArray[np.float64]) -> CholeskyKKT | None:
        """The factorisation, or ``None`` when ``P`` is only semidefinite."""
        try:
            return cls(P)
        except np.linalg.LinAlgError:
            return None

    def point(
        self, qp: QP, rows: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None] | None:
        """``(z, y, y_eq)`` with ``rows`` (and ``A``) held as equalities, or ``None``."""
        E, e = qp.G[rows], qp.h[rows]
        if qp.A is not None:
            assert qp.b is not None
            E, e = np.vstack([E, qp.A]), np.concatenate([e, qp.b])
        g = _lower_solve(self.L, qp.q)
        multipliers = np.zeros(0)
        if e.size:
            W = _lower_solve(self.L, E.T)
            try:
                R = np.linalg.cholesky(W.T @ W)
            except np.linalg.LinAlgError:
                return None
            pivots = np.diag(R)
            if pivots.min() <= 1e-7 * pivots.max():
                return None
            multipliers = _upper_solve(R.T, _lower_solve(R, -(e + W.T @ g)))
            g = g + W @ multipliers
        z = -_upper_solve(self.L.T, g)
        y = np.zeros(qp.m)
        y[rows] = multipliers[: rows.size]
        return z, y, (multipliers[rows.size :] if qp.A is not None else None)


def _lower_solve(L: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """``L⁻¹ b`` for lower-triangular ``L`` (LAPACK ``dtrtrs`` directly: no wrapper checks)."""
    x, info = dtrtrs(L, b, lower=1)
    if info:
        raise np.linalg.LinAlgError(f"singular triangular factor (dtrtrs info {info})")
    return np.asarray(x, dtype=np.float64)


def _upper_solve(U: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """``U⁻¹ b`` for upper-triangular ``U``."""
    x, info = dtrtrs(U, b, lower=0)
    if info:
        raise np.linalg.LinAlgError(f"singular triangular factor (dtrtrs info {info})")
    return np.asarray(x, dtype=np.float64)


def vertex_candidates(
    qp: QP, x: NDArray[np.float64], y: NDArray[np.float64] | None
) -> list[NDArray[np.bool_]]:
    """Guesses of the active set of an answer ``(x, y)``, most likely first, without repeats.

    1. tight rows (slack ≤ 1e-6 (1 + |h_i|)) and priced rows (y_i > 1e-6 max(1, |y|));
    2. priced rows alone (an interior-point answer's slacks on active rows can be large);
    3. tight rows alone (its duals can be spread over weakly active rows);
    4. loosely tight rows (slack ≤ 1e-4 (1 + |h_i|)) and priced rows.
    """
    slack = qp.h - qp.G @ x
    scale = 1.0 + np.abs(qp.h)
    tight = slack <= TIGHT_SLACK * scale
    if y is None:
        priced = np.zeros(qp.m, dtype=bool)
    else:
        priced = y > PRICED_DUAL * max(1.0, float(np.max(np.abs(y), initial=0.0)))
    guesses = [tight | priced, priced, tight, (slack <= LOOSE_SLACK * scale) | priced]
    unique: list[NDArray[np.bool_]] = []
    for guess in guesses:
        if not any(np.array_equal(guess, seen) for seen in unique):
            unique.append(guess)
    return unique


def exact_vertex(
    qp: QP,
    x: NDArray[np.float64],
    y: NDArray[np.float64] | None,
    *,
    kkt: CholeskyKKT | None = None,
    max_iterations: int = 10,
) -> (
    tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, Certificate] | None
):
    """The exact optimum behind an answer ``(x, y)``: the first candidate set that certifies.

    Each of :func:`vertex_candidates` is corrected by :func:`polish_working_set`
    until its KKT point holds at the ``exact`` profile (:data:`PROFILES`). The
    returned point solves the KKT system of its active set to rounding, so it is
    the optimum itself, not a point near it; ``None`` when no candidate certifies
    (then only an exact active-set solve can answer).
    """
    exact = PROFILES["exact"]
    for working in vertex_candidates(qp, x, y):
        found = polish_working_set(qp, working, exact, max_iterations, kkt)
        if found is not None:
            return found
    return None


def polish_working_set(
    qp: QP,
    working: NDArray[np.bool_],
    tol: Tolerances,
    max_iterations: int = 10,
    kkt: CholeskyKKT | None = None,
) -> (
    tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, Certificate] | None
):
    """``(z, y, y_eq, certificate)`` of the exact KKT point from the working set ``working``.

    The set is corrected like a primal-dual active-set method (violated rows
    added, the most negative multiplier dropped) until the point certifies at
    ``tol``; ``None`` when it does not within ``max_iterations``. ``kkt``
    (a :class:`CholeskyKKT` of ``qp.P``) makes each KKT solve cheap; without
    it, or for dependent rows, :func:`kkt_point` solves by least squares.
    """
    working = working.copy()
    for _ in range(max_iterations):
        rows = np.flatnonzero(working)
        point = kkt.point(qp, rows) if kkt is not None else None
        z, y, y_eq = point if point is not None else kkt_point(qp, rows)
        certificate = certify(qp, z, y, tol, y_eq=y_eq)
        if certificate.optimal:
            return z, y, y_eq, certificate
        violated = ~working & (certificate.slack < -tol.primal)
        negative = working & (y < -tol.dual)
        if not violated.any() and not negative.any():
            return None
        working |= violated
        if negative.any():
            working[np.argmin(np.where(working, y, np.inf))] = False
    return None
