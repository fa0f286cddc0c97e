"""The NumPy reference of the range-space kernel (``range_space_ext.cpp``).

:class:`RangeSpaceReference` has the compiled ``tmpc.qp._kernels.RangeSpace``'s
methods and attributes, computes the same numbers with NumPy, and judges each
answer with :func:`tmpc.qp.certificate.certify` itself (at the data's
tolerances), so that the tests check the compiled certificate against tmpc's own.
It is also what :class:`~tmpc.qp.range_space.RangeSpaceKernel` runs when the
extension is not built (slower: some 30 NumPy calls per candidate).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.qp.certificate import Certificate, _residuals_numpy, certificate_from_residuals
from tmpc.qp.dual_active_set import dual_active_set
from tmpc.qp.program import QP
from tmpc.qp.range_space_data import (
    PIVOT_TOLERANCE,
    Candidate,
    Failure,
    RangeSpaceData,
    StepCode,
)

__all__ = ["RangeSpaceReference"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_PREVIOUS, _PREDICTED = int(Candidate.PREVIOUS), int(Candidate.PREDICTED)
_ACTIVE_SET = int(Candidate.ACTIVE_SET)
_DEPENDENT, _UNCERTIFIED = int(Failure.DEPENDENT), int(Failure.UNCERTIFIED)
_TOO_MANY, _STUCK = int(Failure.TOO_MANY), int(Failure.STUCK)


class RangeSpaceReference:
    """The range-space kernel in NumPy (see :mod:`tmpc.qp.range_space` for the math).

    Parameters
    ----------
    data:
        The precomputed :class:`~tmpc.qp.range_space_data.RangeSpaceData`.
    max_rounds:
        Repair rounds per candidate.
    """

    def __init__(self, data: RangeSpaceData, max_rounds: int) -> None:
        self.data, self.max_rounds, self.pivot = data, max_rounds, PIVOT_TOLERANCE
        n, m = data.n, data.m
        self.z, self.y, self.slack = np.zeros(n), np.zeros(m), np.zeros(m)
        self.probabilities, self.values, self.ray = np.zeros(m), np.zeros(14), np.zeros(m)
        self.max_iterations = 4 * (m + n) + 100
        self.active = np.zeros(m, dtype=bool)
        self.candidate, self.rounds, self.failure = -1, 0, 0
        self.has_previous = False
        self._forward: Callable[[FloatArray], FloatArray] | None = None
        self._qp: QP | None = None
        self._zu = np.zeros(n)

    def solve_mask(self, theta: ArrayLike, mask: ArrayLike, candidate: int) -> int:
        """Solve and certify on the rows ``mask``: the rounds used, or a failure code."""
        self._prepare(theta)
        return self._attempt(self._rows(mask, bool), candidate)

    def solve_probabilities(
        self, theta: ArrayLike, probabilities: ArrayLike, threshold: float, candidate: int
    ) -> int:
        """:meth:`solve_mask` on the rows with ``probabilities >= threshold``."""
        self._prepare(theta)
        return self._attempt(self._rows(probabilities, float) >= threshold, candidate)

    def solve_complete(self, theta: ArrayLike, mask: ArrayLike, candidate: int) -> int:
        """The dual active-set method from the rows ``mask``: iterations or a failure code."""
        self._prepare(theta)
        return self._complete(self._rows(mask, bool), candidate)

    def step(
        self, theta: ArrayLike, use_previous: bool, threshold: float, complete: bool = True
    ) -> int:
        """The shifted previous set, then the forward's prediction, each as it is; then
        (``complete``) the active-set method from the prediction (or the shifted set): the
        candidate or a :class:`StepCode`."""
        theta = self._prepare(theta)
        previous = use_previous and self.has_previous
        start = self.active[self.data.shift] if previous else np.zeros(self.data.m, dtype=bool)
        if previous and self._attempt(start, _PREVIOUS, 0) >= 0:
            return _PREVIOUS
        if self._forward is not None:
            self.probabilities[:] = self._forward(theta)
            start = self.probabilities >= threshold
            if self._attempt(start, _PREDICTED, 0) >= 0:
                return _PREDICTED
        if not complete:
            return int(StepCode.NUMERICAL)
        code = self._complete(start, _ACTIVE_SET)
        if code >= 0:
            return self.candidate
        return int(StepCode.INFEASIBLE if code == Failure.INFEASIBLE else StepCode.NUMERICAL)

    def set_forward(self, forward: Callable[[FloatArray], FloatArray] | None) -> None:
        """The predictor :meth:`step` runs: θ ↦ ``(m,)`` probabilities."""
        self._forward = forward

    def reset(self) -> None:
        """Forget the previous set."""
        self.has_previous = False

    def _rows(self, values: ArrayLike, dtype: type) -> NDArray[Any]:
        array: NDArray[Any] = np.asarray(values, dtype=dtype)
        if array.shape != (self.data.m,):
            raise ValueError(f"a per-row array must have shape ({self.data.m},)")
        return array

    def _prepare(self, theta: ArrayLike) -> FloatArray:
        """θ checked; z_u(θ) and the QP at θ (shared by the candidates of one step)."""
        data, family = self.data, self.data.qp
        array = np.asarray(theta, dtype=float)
        if array.shape != (data.d,):
            raise ValueError(f"θ must have shape ({data.d},)")
        if not np.isfinite(array).all():
            raise ValueError("θ has NaN or infinite entries")
        with np.errstate(over="ignore", invalid="ignore"):  # reported just below
            self._zu = data.z0 + data.z_theta @ array
            q, h = family.q0 + family.q_theta @ array, family.h0 + family.h_theta @ array
        if not (np.isfinite(self._zu).all() and np.isfinite(q).all() and np.isfinite(h).all()):
            raise ValueError(
                "θ is finite but so large that q(θ) or h(θ) overflows; check the units and "
                "scaling of θ"
            )
        self._qp = QP.trusted(family.P, q, family.G, h, None, None, family.rows)
        return array

    def _attempt(self, working: BoolArray, candidate: int, max_rounds: int = -1) -> int:
        """Solve on ``working``, certify, repair (``max_rounds``, the kernel's own by
        default): the rounds used, or a failure code."""
        working = working.copy()
        rounds = self.max_rounds if max_rounds < 0 else max_rounds
        for round_ in range(rounds + 1):
            solved = self._solve(working)
            if solved is None:
                self.failure = _TOO_MANY if working.sum() > self.data.n else _DEPENDENT
                return self.failure
            z, y = solved
            certificate = self._certify(z, y)
            if certificate.optimal:
                return self._accept(z, y, certificate, working, candidate, round_)
            if round_ == rounds:
                self.failure = _UNCERTIFIED
                return self.failure
            bounds = certificate.bounds
            drop = working & (y < -bounds["dual_sign"])
            add = ~working & (certificate.slack < -bounds["primal"])
            if not (drop.any() or add.any()):
                self.failure = _STUCK
                return self.failure
            working = (working & ~drop) | add
        raise AssertionError("unreachable")  # pragma: no cover

    def _complete(self, start: BoolArray, candidate: int) -> int:
        """The dual active-set method from ``start``, its answer certified (two passes, as
        the compiled kernel): the iterations, or a failure code."""
        data, qp = self.data, self._qp
        assert qp is not None
        su = qp.h - qp.G @ self._zu
        total = 0
        for _ in range(2):
            answer = dual_active_set(
                data.S, su, start, data.n, tolerance=0.1 * data.tolerances.primal,
                pivot=self.pivot, max_iterations=self.max_iterations,
            )  # fmt: skip
            if answer.code < 0:
                self.ray[:] = answer.ray
                self.failure = answer.code
                return self.failure
            total += answer.code
            rows = np.flatnonzero(answer.working)
            y = answer.multipliers * answer.working
            z = self._zu - data.gain.T @ y
            for _ in range(3):  # certify; else refine λ_W on S_WW (as the compiled kernel)
                certificate = self._certify(z, y)
                if certificate.optimal:
                    label = candidate if total == 0 else _ACTIVE_SET
                    return self._accept(z, y, certificate, answer.working, label, total)
                step = np.linalg.solve(data.S[np.ix_(rows, rows)], qp.G[rows] @ z - qp.h[rows])
                y[rows] += step
                z = z - data.gain[rows].T @ step
            start = answer.working
        self.failure = _UNCERTIFIED
        return self.failure

    def _accept(
        self, z: FloatArray, y: FloatArray, certificate: Certificate, working: BoolArray,
        candidate: int, rounds: int,
    ) -> int:  # fmt: skip
        """Keep a certified answer (the next step shifts ``working``): ``rounds``."""
        self.z[:], self.y[:], self.slack[:] = z, y, certificate.slack
        self.active[:] = working
        self.has_previous, self.candidate, self.rounds = True, candidate, rounds
        return rounds

    def _solve(self, working: BoolArray) -> tuple[FloatArray, FloatArray] | None:
        """``(z, y)`` on ``working`` by the range-space equations, or ``None`` (dependent)."""
        data, qp = self.data, self._qp
        assert qp is not None
        rows = np.flatnonzero(working)
        if rows.size > data.n:
            return None
        S = data.S[np.ix_(rows, rows)]
        factor = _checked_cholesky(S, self.pivot)
        if factor is None:
            return None
        residual = qp.G[rows] @ self._zu - qp.h[rows]  # -s_u,W
        lam = (
            np.linalg.solve(factor.T, np.linalg.solve(factor, residual)) if rows.size else residual
        )
        y = np.zeros(data.m)
        y[rows] = lam
        return self._zu - data.gain[rows].T @ lam, y

    def _certify(self, z: FloatArray, y: FloatArray) -> Certificate:
        """tmpc's certificate of ``(z, y)`` for the QP at θ; its residuals kept in ``values``."""
        assert self._qp is not None
        residuals = _residuals_numpy(self._qp, z, y, None)
        self.values[:] = residuals[1:]
        return certificate_from_residuals(residuals, y, self.data.tolerances)


def _checked_cholesky(S: FloatArray, pivot: float) -> FloatArray | None:
    """The lower Cholesky factor of ``S``, or ``None`` when a pivot ``L_jj²`` is at most
    ``pivot · S_jj`` (the compiled kernel's test, on the same left-looking recurrence)."""
    k = S.shape[0]
    L = np.zeros_like(S)
    for j in range(k):
        square = S[j, j] - L[j, :j] @ L[j, :j]
        if not square > pivot * S[j, j]:
            return None
        L[j, j] = np.sqrt(square)
        L[j + 1 :, j] = (S[j + 1 :, j] - L[j + 1 :, :j] @ L[j, :j]) / L[j, j]
    return L
