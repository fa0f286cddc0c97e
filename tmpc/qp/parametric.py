r"""Parametric quadratic programs: the family of QPs one MPC controller solves.

A :class:`ParametricQP` is the family of QPs an MPC controller solves: ``P``,
``G`` (and ``A``) are fixed, the vectors are affine in the parameter θ
(initial state, reference, ...):

.. math::

    q(θ) = q_0 + Q_θ θ,\qquad h(θ) = h_0 + H_θ θ,\qquad b(θ) = b_0 + B_θ θ.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError, InvalidProblemError
from tmpc.qp.program import QP, QPBase, as_matrix, check_convex, real_array
from tmpc.qp.rows import RowMetadata

__all__ = ["ParametricQP"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ParametricQP(QPBase):
    r"""A family of QPs with fixed matrices and vectors affine in a parameter θ.

    .. math::

        \min_z \tfrac12 z^\top P z + (q_0 + Q_θ θ)^\top z
        \quad\text{s.t.}\quad G z \le h_0 + H_θ θ,\; A z = b_0 + B_θ θ.

    Parameters
    ----------
    P:
        ``(n, n)`` fixed Hessian, symmetric positive semidefinite.
    G:
        ``(m, n)`` fixed one-sided inequality rows.
    q0, q_theta:
        ``(n,)`` and ``(n, d)``: the affine map θ ↦ q.
    h0, h_theta:
        ``(m,)`` and ``(m, d)``: the affine map θ ↦ h.
    A, b0, b_theta:
        ``(p, n)``, ``(p,)``, ``(p, d)``: equality rows and θ ↦ b, or ``None``.
    rows:
        Metadata of the ``m`` inequality rows.
    name:
        Short name for messages (e.g. the robot).
    """

    P: FloatArray
    G: FloatArray
    q0: FloatArray
    q_theta: FloatArray
    h0: FloatArray
    h_theta: FloatArray
    A: FloatArray | None = None
    b0: FloatArray | None = None
    b_theta: FloatArray | None = None
    rows: RowMetadata = field(default=None)  # type: ignore[assignment]
    name: str = "qp"

    def __post_init__(self) -> None:
        P = self._square_hessian(self.P, "ParametricQP")
        n = P.shape[0]
        check_convex(P)
        q_theta = as_matrix(self.q_theta, "q_theta", (n, None))
        d = q_theta.shape[1]
        G = as_matrix(self.G, "G", (None, n))
        m = G.shape[0]
        values: dict[str, FloatArray | None] = {
            "P": P,
            "G": G,
            "q0": as_matrix(self.q0, "q0", (n,)),
            "q_theta": q_theta,
            "h0": as_matrix(self.h0, "h0", (m,)),
            "h_theta": as_matrix(self.h_theta, "h_theta", (m, d)),
            "A": None,
            "b0": None,
            "b_theta": None,
        }
        if self.A is not None:
            A = as_matrix(self.A, "A", (None, n))
            p = A.shape[0]
            values["A"] = A
            values["b0"] = as_matrix(np.zeros(p) if self.b0 is None else self.b0, "b0", (p,))
            values["b_theta"] = as_matrix(
                np.zeros((p, d)) if self.b_theta is None else self.b_theta, "b_theta", (p, d)
            )
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "rows", self._structured_rows(self.rows, G))

    @property
    def n_params(self) -> int:
        """Dimension ``d`` of θ."""
        return self.q_theta.shape[1]

    def check_theta(self, theta: ArrayLike) -> FloatArray:
        """θ as a float array of shape ``(d,)`` or ``(k, d)``, or a clear error."""
        return self._checked_theta(theta)[0]

    def _checked_theta(self, theta: ArrayLike) -> tuple[FloatArray, float]:
        """:meth:`check_theta`'s array and its largest magnitude ``max |θ|``."""
        array = real_array(theta, "θ", InvalidParameterError)
        d = self.n_params
        if array.ndim not in (1, 2) or array.shape[-1] != d:
            raise InvalidParameterError(
                f"θ has shape {array.shape}; {self.name} expects ({d},) or (k, {d})"
            )
        peak = float(np.abs(array).max()) if array.size else 0.0  # NaN or inf when θ has one
        if not math.isfinite(peak):
            bad = np.argwhere(~np.isfinite(np.atleast_2d(array)))[0]
            raise InvalidParameterError(
                f"θ has NaN or infinite entries (first at {tuple(int(i) for i in bad)}); "
                "an MPC parameter (state, reference) must be finite"
            )
        return array, peak

    def linear_terms(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """``(q, h, b)`` for θ of shape ``(d,)`` or, vectorised, ``(k, d)``.

        One product with the stacked map ``[Q_θ; H_θ; B_θ]`` (built once);
        ``q``, ``h`` and ``b`` are views into its result. A finite θ so large
        that they overflow raises :class:`InvalidParameterError`.
        """
        theta, peak = self._checked_theta(theta)
        offset, stacked = self._stacked
        if peak <= self._overflow_free_peak:  # then |q|, |h|, |b| < the largest float
            values = offset + stacked @ theta if theta.ndim == 1 else offset + theta @ stacked.T
        else:
            with np.errstate(over="ignore", invalid="ignore"):  # reported just below
                values = offset + stacked @ theta if theta.ndim == 1 else offset + theta @ stacked.T
            self._check_overflow(theta, values)
        n, m = self.n, self.m
        q, h = values[..., :n], values[..., n : n + m]
        return q, h, (values[..., n + m :] if self.A is not None else None)

    @functools.cached_property
    def _overflow_free_peak(self) -> float:
        """The largest ``max |θ|`` for which ``q, h, b`` cannot overflow.

        Each entry of ``offset + S θ`` is at most ``max|offset| + ‖S‖∞ max|θ|``
        in magnitude; both terms kept under half the largest float keep it finite.
        """
        offset, stacked = self._stacked
        half = 0.5 * float(np.finfo(np.float64).max)
        if float(np.max(np.abs(offset), initial=0.0)) > half:
            return -1.0  # absurd offsets: check every θ
        row_sums = float(np.max(np.abs(stacked).sum(axis=1), initial=0.0))
        return half / row_sums if row_sums > 0.0 else math.inf

    def _check_overflow(self, theta: FloatArray, values: FloatArray) -> None:
        """Raise :class:`InvalidParameterError` when a finite θ gave non-finite ``q, h, b``."""
        bad = ~np.isfinite(values)
        if not bad.any():
            return
        n, m = self.n, self.m
        parts = [("q(θ)", bad[..., :n]), ("h(θ)", bad[..., n : n + m])]
        if self.A is not None:
            parts.append(("b(θ)", bad[..., n + m :]))
        names = [name for name, mask in parts if mask.any()]
        where = ""
        if theta.ndim == 2:
            where = f" (first in batch row {int(np.flatnonzero(bad.any(axis=1))[0])})"
        raise InvalidParameterError(
            f"θ is finite but too large (max |θ| = {float(np.abs(theta).max()):.3g}): "
            f"{' and '.join(names)} overflow{'s' if len(names) == 1 else ''} to inf/NaN in "
            f"float64{where}; {self.name} expects θ (state, reference) in physical units of "
            "moderate size: check the units and scaling of θ"
        )

    @functools.cached_property
    def _stacked(self) -> tuple[FloatArray, FloatArray]:
        maps = [self.q_theta, self.h_theta]
        offsets = [self.q0, self.h0]
        if self.A is not None:
            assert self.b0 is not None and self.b_theta is not None
            maps.append(self.b_theta)
            offsets.append(self.b0)
        return np.concatenate(offsets), np.ascontiguousarray(np.vstack(maps))

    def instantiate(self, theta: ArrayLike) -> QP:
        """The QP for one θ of shape ``(d,)`` (see :meth:`instantiate_batch`)."""
        q, h, b = self.linear_terms(theta)
        if q.ndim != 1:
            raise InvalidParameterError(
                f"instantiate takes one θ of shape ({self.n_params},); "
                "use instantiate_batch for a batch (k, d)"
            )
        return QP.trusted(self.P, q, self.G, h, self.A, b, self.rows)

    def instantiate_batch(self, theta: ArrayLike) -> list[QP]:
        """The QPs of a batch θ of shape ``(k, d)``, vectorised over the batch."""
        q, h, b = self.linear_terms(np.atleast_2d(real_array(theta, "θ", InvalidParameterError)))
        return [
            QP.trusted(self.P, q[i], self.G, h[i], self.A, None if b is None else b[i], self.rows)
            for i in range(q.shape[0])
        ]

    def compose(self, matrix: ArrayLike, offset: ArrayLike | None = None) -> ParametricQP:
        """Re-parametrise by θ_old = ``matrix`` @ θ_new + ``offset``.

        Used to map a robot's low-dimensional parameter (initial state, target
        velocity, ...) onto the full MPC parameter (initial state, reference
        trajectory).
        """
        M = real_array(matrix, "compose: matrix")
        if M.ndim != 2 or M.shape[0] != self.n_params:
            raise InvalidProblemError(
                f"compose: matrix has shape {M.shape}, expected ({self.n_params}, d_new)"
            )
        c = np.zeros(self.n_params) if offset is None else real_array(offset, "compose: offset")
        b0 = b_theta = None
        if self.A is not None:
            assert self.b0 is not None and self.b_theta is not None
            b0, b_theta = self.b0 + self.b_theta @ c, self.b_theta @ M
        return ParametricQP(
            self.P,
            self.G,
            self.q0 + self.q_theta @ c,
            self.q_theta @ M,
            self.h0 + self.h_theta @ c,
            self.h_theta @ M,
            self.A,
            b0,
            b_theta,
            self.rows,
            self.name,
        )
