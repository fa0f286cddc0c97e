r"""The analytic solution of a QP for a given active set (the paper's Lemma 2).

With the active rows ``G_𝒜 z <= h_𝒜`` held as equalities together with
``A z = b``, write ``E = [G_𝒜; A]`` and ``e = [h_𝒜; b]``. The QP's optimum is
then the solution of the equality-constrained QP, i.e. of its KKT system

.. math::

    \begin{pmatrix} P & E^\top \\ E & 0 \end{pmatrix}
    \begin{pmatrix} x \\ λ \end{pmatrix} =
    \begin{pmatrix} -q \\ e \end{pmatrix},
    \qquad λ = (y_𝒜, y_\text{eq}),

provided the guess is right: ``y_𝒜 >= 0`` and the inactive rows hold. Both
are checked; a wrong guess raises :class:`~tmpc.errors.WrongActiveSetError`.

No inverse is formed. When ``P`` is positive definite (Cholesky ``P = LLᵀ``
with a trustworthy condition estimate) the Schur complement is used:
``W = L⁻¹Eᵀ``, ``W = QR`` (so ``E P⁻¹ Eᵀ = RᵀR`` without squaring the
condition number), ``RᵀR λ = -(e + Wᵀ L⁻¹ q)`` and
``x = -L⁻ᵀ(L⁻¹q + Wλ)`` — the paper's formula
``x = P⁻¹(Eᵀ(EP⁻¹Eᵀ)⁻¹(EP⁻¹q + e) - q)``, whose text states the λ equation
with the wrong sign (``λ = -(EP⁻¹Eᵀ)⁻¹(EP⁻¹q + e)``). Otherwise (``P`` only
semidefinite) the whole KKT matrix is LU-factored. Dependent active rows or
an ill-conditioned system (LAPACK condition estimates ``dpocon``, ``dtrcon``,
``dgecon``) raise :class:`~tmpc.errors.SingularKKTError`.

:class:`KKTFactorization` holds the factors for a fixed ``(P, E)``: new
``(q, e)`` cost triangular solves only. :func:`affine_kkt_map` goes one step
further for a :class:`~tmpc.qp.parametric.ParametricQP` and a fixed active set: the
solution is affine in θ, ``x(θ) = Kθ + k``, ``λ(θ) = Lθ + l``, and so are the
inactive rows' slacks, so the analytic path becomes matrix–vector products
and a sign check.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from tmpc.errors import InvalidProblemError, SingularKKTError, WrongActiveSetError
from tmpc.qp.certificate import PROFILES, Tolerances
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_OPTIMAL

__all__ = [
    "DEFAULT_MAX_CONDITION",
    "AffineKKTMap",
    "KKTFactorization",
    "KKTResult",
    "affine_kkt_map",
    "solve_kkt",
]

FloatArray = NDArray[np.float64]
DEFAULT_MAX_CONDITION = 1e12  # the largest condition number of a KKT system that is trusted


@dataclass(frozen=True)
class KKTResult:
    """The analytic solution for one active set, and whether the guess was right.

    Attributes
    ----------
    x:
        ``(n,)`` solution of the equality-constrained QP (``None`` if singular).
    y:
        ``(m,)`` inequality duals, zero on the inactive rows (``None`` if singular).
    y_eq:
        ``(p,)`` equality duals (``None`` without equalities or if singular).
    active:
        ``(m,)`` the active set that was used.
    status:
        ``"optimal"``, ``"wrong_active_set"`` or ``"singular"``.
    rcond:
        Estimated reciprocal condition number of the KKT system (0 when singular).
    negative_duals:
        Active rows whose dual is below ``-tolerance`` (wrong sign).
    violated_rows:
        Inactive rows violated by ``x`` beyond the tolerance.
    message:
        What went wrong, in words (empty when optimal).
    setup_time, solve_time:
        Seconds spent factoring, and in the triangular solves and checks.
    """

    x: FloatArray | None
    y: FloatArray | None
    y_eq: FloatArray | None
    active: NDArray[np.bool_]
    status: str
    rcond: float
    negative_duals: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    violated_rows: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    message: str = ""
    setup_time: float = 0.0
    solve_time: float = 0.0

    @property
    def optimal(self) -> bool:
        """True when the active set was right (KKT conditions hold)."""
        return self.status == STATUS_OPTIMAL


#: Statuses of a KKTResult besides STATUS_OPTIMAL: a wrong active set, a singular system.
STATUS_WRONG = "wrong_active_set"
STATUS_SINGULAR = "singular"


class KKTFactorization:
    """Factors of the KKT matrix of ``min ½xᵀPx + qᵀx`` s.t. ``E x = e``.

    Parameters
    ----------
    P:
        ``(n, n)`` symmetric positive semidefinite Hessian.
    E:
        ``(k, n)`` equality rows (active inequality rows, then ``A``).
    max_condition:
        Largest trusted condition number; above it (or for dependent rows)
        :class:`~tmpc.errors.SingularKKTError` is raised.
    """

    def __init__(
        self, P: FloatArray, E: FloatArray, *, max_condition: float = DEFAULT_MAX_CONDITION
    ) -> None:
        self.n, self.k = P.shape[0], E.shape[0]
        self.max_condition = max_condition
        if self.k > self.n:
            raise SingularKKTError(
                f"{self.k} equality rows (active rows and A) on {self.n} variables are "
                "necessarily dependent: the active set is degenerate; drop weakly active "
                "rows from the guess or solve the QP with an active-set solver"
            )
        self._L: FloatArray | None = None
        self._lu: tuple[FloatArray, NDArray[np.int32]] | None = None
        if not self._schur(P, E):
            self._full(P, E)

    def _schur(self, P: FloatArray, E: FloatArray) -> bool:
        """Cholesky of ``P`` and QR of ``L⁻¹Eᵀ``; false when ``P`` is not definite enough."""
        L, info = lapack.dpotrf(P, lower=1, clean=1)
        if info != 0:
            return False
        rcond_P, _ = lapack.dpocon(L, np.linalg.norm(P, 1), uplo="L")
        if not rcond_P * self.max_condition > 1.0:
            return False
        W = scipy.linalg.solve_triangular(L, E.T, lower=True, check_finite=False)
        rcond = float(rcond_P)
        R = np.zeros((0, 0))
        if self.k:
            R = scipy.linalg.qr(W, mode="r", check_finite=False)[0][: self.k]
            rcond_R, _ = lapack.dtrcon(R, norm="1", uplo="U")
            rcond = min(rcond, float(rcond_R) ** 2)
        self._check(rcond)
        self._L, self._W, self._R, self.rcond = L, W, R, rcond
        return True

    def _full(self, P: FloatArray, E: FloatArray) -> None:
        """LU of the whole KKT matrix (``P`` semidefinite)."""
        n, k = self.n, self.k
        K = np.zeros((n + k, n + k))
        K[:n, :n], K[:n, n:], K[n:, :n] = P, E.T, E
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
            lu, piv = scipy.linalg.lu_factor(K, check_finite=False)
        rcond, _ = lapack.dgecon(lu, np.linalg.norm(K, 1), norm="1")
        self._check(float(rcond))
        self._lu, self.rcond = (lu, piv), float(rcond)

    def _check(self, rcond: float) -> None:
        if not rcond * self.max_condition > 1.0:
            condition = np.inf if rcond == 0 else 1.0 / rcond
            raise SingularKKTError(
                f"the KKT system is singular or ill-conditioned (condition ≈ {condition:.3g} > "
                f"{self.max_condition:.3g}): the active rows are (nearly) linearly dependent, "
                "or P is singular on their null space; drop weakly active rows from the guess "
                "or solve the QP with a QP solver"
            )

    @property
    def method(self) -> str:
        """``"schur"`` (Cholesky + QR) or ``"lu"`` (whole KKT matrix)."""
        return "schur" if self._L is not None else "lu"

    def solve(self, q: ArrayLike, e: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(x, λ)`` for ``q`` of shape ``(n,)`` or ``(n, r)`` and ``e`` ``(k,)`` or ``(k, r)``."""
        q = np.asarray(q, dtype=float)
        e = np.asarray(e, dtype=float)
        if self._L is not None:
            solve = scipy.linalg.solve_triangular
            v = solve(self._L, q, lower=True, check_finite=False)
            lam = np.zeros((0, *q.shape[1:]))
            if self.k:
                rhs = -(e + self._W.T @ v)
                lam = solve(self._R, solve(self._R, rhs, trans="T", check_finite=False))
                v = v + self._W @ lam
            x = -solve(self._L, v, lower=True, trans="T", check_finite=False)
            return x, lam
        assert self._lu is not None
        solution = scipy.linalg.lu_solve(self._lu, np.concatenate([-q, e]), check_finite=False)
        return solution[: self.n], solution[self.n :]


def _active_mask(active: ArrayLike, m: int) -> NDArray[np.bool_]:
    mask = np.asarray(active)
    if mask.dtype != np.bool_ or mask.shape != (m,):
        raise InvalidProblemError(
            f"active set must be a boolean mask of shape ({m},), got {mask.dtype} {mask.shape}"
        )
    return mask


def _equality_rows(G: FloatArray, A: FloatArray | None, rows: NDArray[np.int64]) -> FloatArray:
    return G[rows] if A is None else np.vstack([G[rows], A])


def _verdict(
    slack: FloatArray,
    h_inactive: FloatArray,
    y_active: FloatArray,
    rows: NDArray[np.int64],
    inactive: NDArray[np.int64],
    tol: Tolerances,
) -> tuple[str, NDArray[np.int64], NDArray[np.int64], str]:
    """Wrong-sign duals and violated inactive rows; bounds scaled like certify's (on |y|, |h|)."""
    dual_bound = tol.dual + tol.relative * float(np.max(np.abs(y_active), initial=0.0))
    primal_bound = tol.primal + tol.relative * max(
        float(np.max(np.abs(h_inactive), initial=0.0)), 1.0
    )
    negative = rows[y_active < -dual_bound]
    violated = inactive[slack < -primal_bound]
    if not negative.size and not violated.size:
        return STATUS_OPTIMAL, negative, violated, ""
    parts = []
    if negative.size:
        parts.append(
            f"{negative.size} active rows have a negative multiplier (rows {negative[:5]})"
        )
    if violated.size:
        parts.append(f"{violated.size} inactive rows are violated (rows {violated[:5]})")
    message = "; ".join(parts) + ": the guessed active set is not the optimal one"
    return STATUS_WRONG, negative, violated, message


def _finish(result: KKTResult, raise_errors: bool) -> KKTResult:
    if raise_errors and result.status == STATUS_WRONG:
        raise WrongActiveSetError(
            f"{result.message}; solve the reduced or full QP with a solver instead"
        )
    return result


def solve_kkt(
    qp: QP,
    active: ArrayLike,
    *,
    tol: Tolerances | str = "default",
    max_condition: float = DEFAULT_MAX_CONDITION,
    raise_errors: bool = True,
) -> KKTResult:
    """Solve ``qp`` assuming the rows ``active`` (boolean mask) hold with equality.

    Raises :class:`~tmpc.errors.SingularKKTError` for dependent active rows or
    an ill-conditioned system, :class:`~tmpc.errors.WrongActiveSetError` when
    a multiplier is negative or an inactive row is violated; with
    ``raise_errors=False`` the returned :class:`KKTResult` reports both instead.
    """
    tolerances = PROFILES[tol] if isinstance(tol, str) else tol
    mask = _active_mask(active, qp.m)
    rows = np.flatnonzero(mask)
    start = time.perf_counter()
    try:
        factors = KKTFactorization(
            qp.P, _equality_rows(qp.G, qp.A, rows), max_condition=max_condition
        )
    except SingularKKTError as error:
        if raise_errors:
            raise
        return KKTResult(None, None, None, mask, STATUS_SINGULAR, 0.0, message=str(error))
    setup_time = time.perf_counter() - start
    start = time.perf_counter()
    e = qp.h[rows] if qp.b is None else np.concatenate([qp.h[rows], qp.b])
    x, lam = factors.solve(qp.q, e)
    y = np.zeros(qp.m)
    y[rows] = lam[: rows.size]
    inactive = np.flatnonzero(~mask)
    slack = qp.h[inactive] - qp.G[inactive] @ x
    status, negative, violated, message = _verdict(
        slack, qp.h[inactive], y[rows], rows, inactive, tolerances
    )
    result = KKTResult(
        x, y, lam[rows.size :].copy() if qp.p else None, mask, status, factors.rcond,
        negative, violated, message, setup_time, time.perf_counter() - start,
    )  # fmt: skip
    return _finish(result, raise_errors)


@dataclass(frozen=True, eq=False)
class AffineKKTMap:
    """``x(θ) = Kθ + k`` and the duals ``y_𝒜(θ) = L θ + l`` for a fixed active set.

    Attributes
    ----------
    active:
        ``(m,)`` the active set.
    K, k:
        ``(n, d)`` and ``(n,)``: the primal map.
    L, l:
        ``(|𝒜|, d)`` and ``(|𝒜|,)``: duals of the active rows (in row order).
    L_eq, l_eq:
        ``(p, d)`` and ``(p,)``: equality duals (``p = 0`` without equalities).
    S, s:
        ``(m - |𝒜|, d)`` and ``(m - |𝒜|,)``: slacks ``h - G x`` of the inactive rows.
    H, h:
        The inactive rows' ``h(θ) = Hθ + h`` (for the relative tolerance).
    rcond:
        Reciprocal condition estimate of the KKT system.
    """

    active: NDArray[np.bool_]
    K: FloatArray
    k: FloatArray
    L: FloatArray
    l: FloatArray  # noqa: E741
    L_eq: FloatArray
    l_eq: FloatArray
    S: FloatArray
    s: FloatArray
    H: FloatArray
    h: FloatArray
    rcond: float

    def evaluate(
        self, theta: ArrayLike, *, tol: Tolerances | str = "default", raise_errors: bool = True
    ) -> KKTResult:
        """The solution for one θ ``(d,)``: two products and a sign check."""
        tolerances = PROFILES[tol] if isinstance(tol, str) else tol
        start = time.perf_counter()
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.K.shape[1],):
            raise InvalidProblemError(
                f"θ has shape {theta.shape}, expected ({self.K.shape[1]},) for this map"
            )
        x = self.K @ theta + self.k
        rows, inactive = np.flatnonzero(self.active), np.flatnonzero(~self.active)
        y = np.zeros(self.active.size)
        y[rows] = self.L @ theta + self.l
        status, negative, violated, message = _verdict(
            self.S @ theta + self.s, self.H @ theta + self.h, y[rows], rows, inactive, tolerances
        )
        y_eq = self.L_eq @ theta + self.l_eq if self.L_eq.shape[0] else None
        result = KKTResult(
            x, y, y_eq, self.active, status, self.rcond, negative, violated, message,
            solve_time=time.perf_counter() - start,
        )  # fmt: skip
        return _finish(result, raise_errors)


def affine_kkt_map(
    parametric: ParametricQP, active: ArrayLike, *, max_condition: float = DEFAULT_MAX_CONDITION
) -> AffineKKTMap:
    """The affine solution maps of ``parametric`` for the active set ``active``.

    One factorisation, then one solve with ``d + 1`` right-hand sides (the
    offset and each column of the parameter maps). Raises
    :class:`~tmpc.errors.SingularKKTError` like :func:`solve_kkt`.
    """
    mask = _active_mask(active, parametric.m)
    rows, inactive = np.flatnonzero(mask), np.flatnonzero(~mask)
    factors = KKTFactorization(
        parametric.P, _equality_rows(parametric.G, parametric.A, rows), max_condition=max_condition
    )
    q = np.column_stack([parametric.q0, parametric.q_theta])
    e = np.column_stack([parametric.h0[rows], parametric.h_theta[rows]])
    p = parametric.p
    if p:
        assert parametric.b0 is not None and parametric.b_theta is not None
        e = np.vstack([e, np.column_stack([parametric.b0, parametric.b_theta])])
    X, lam = factors.solve(q, e)
    G_in = parametric.G[inactive]
    h_in = np.column_stack([parametric.h0[inactive], parametric.h_theta[inactive]])
    slack = h_in - G_in @ X
    n_active = rows.size
    return AffineKKTMap(
        active=mask,
        K=X[:, 1:], k=X[:, 0],
        L=lam[:n_active, 1:], l=lam[:n_active, 0],
        L_eq=lam[n_active:, 1:], l_eq=lam[n_active:, 0],
        S=slack[:, 1:], s=slack[:, 0],
        H=h_in[:, 1:], h=h_in[:, 0],
        rcond=factors.rcond,
    )  # fmt: skip
