r"""Quadratic programs and parametric quadratic programs.

A :class:`QP` follows the qpsolvers convention

.. math::

    \min_z \tfrac12 z^\top P z + q^\top z
    \quad\text{s.t.}\quad G z \le h,\; A z = b,

with **one-sided** inequality rows: one row of ``G`` is one constraint and one
label of the active-set classifiers. A two-sided bound ``l <= c^T z <= u`` is
two rows, ``c^T z <= u`` and ``-c^T z <= -l``; :class:`RowMetadata` records
which rows are such pairs, the MPC stage of each row and the physical quantity
it limits.

A :class:`ParametricQP` is the family of QPs an MPC controller solves: ``P``,
``G`` (and ``A``) are fixed, the vectors are affine in the parameter θ
(initial state, reference, ...):

.. math::

    q(θ) = q_0 + Q_θ θ,\qquad h(θ) = h_0 + H_θ θ,\qquad b(θ) = b_0 + B_θ θ.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.certificate import Certificate, Tolerances, certify
from tmpc.errors import InvalidParameterError, InvalidProblemError, NonConvexError
from tmpc.rows import RowMetadata, bound_structure, find_row_pairs

__all__ = [
    "QP",
    "Certificate",
    "ParametricQP",
    "RowMetadata",
    "Tolerances",
    "bound_structure",
    "certify",
    "check_convex",
    "find_row_pairs",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def check_convex(P: FloatArray, name: str = "P") -> None:
    """Raise :class:`NonConvexError` unless ``P`` is symmetric positive semidefinite."""
    scale = max(float(np.abs(P).max(initial=0.0)), 1.0)
    asymmetry = float(np.abs(P - P.T).max(initial=0.0))
    if asymmetry > 1e-9 * scale:
        raise NonConvexError(
            f"{name} is not symmetric (max |{name} - {name}^T| = {asymmetry:.3g}); "
            f"pass the symmetric part ({name} + {name}^T) / 2, which defines the same objective"
        )
    if P.size:
        smallest = float(np.linalg.eigvalsh(0.5 * (P + P.T))[0])
        if smallest < -1e-9 * scale:
            raise NonConvexError(
                f"{name} is indefinite (smallest eigenvalue {smallest:.3g}): the QP is not "
                "convex; check the sign of the cost weights or add a regularisation"
            )


def _as_matrix(value: ArrayLike | None, name: str, shape: tuple[int | None, ...]) -> FloatArray:
    try:
        array = np.array(value, dtype=float)  # always a copy: QPs do not alias user data
    except (TypeError, ValueError) as error:
        raise InvalidProblemError(f"{name} is not a numeric array: {error}") from error
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=False)
    ):
        wanted = tuple("*" if s is None else s for s in shape)
        raise InvalidProblemError(f"{name} has shape {array.shape}, expected {wanted}")
    if not np.all(np.isfinite(array)):
        bad = int(np.size(array) - np.count_nonzero(np.isfinite(array)))
        raise InvalidProblemError(
            f"{name} has {bad} NaN or infinite entries; remove rows without a finite "
            "limit and check the data that built the problem"
        )
    return array


@dataclass(frozen=True, eq=False)
class QP:
    r"""A convex QP :math:`\min \tfrac12 z^\top P z + q^\top z` s.t. ``G z <= h``, ``A z = b``.

    Parameters
    ----------
    P:
        ``(n, n)`` symmetric positive semidefinite Hessian.
    q:
        ``(n,)`` linear cost.
    G, h:
        ``(m, n)`` and ``(m,)``: one-sided inequality rows (``m`` may be 0).
    A, b:
        ``(p, n)`` and ``(p,)``: equality rows, or ``None``.
    rows:
        Metadata of the inequality rows; generic names when omitted.

    The constructor validates shapes and finiteness (and convexity when
    ``check_convexity``); :meth:`trusted` skips every check for data that comes
    from an already validated :class:`ParametricQP`.
    """

    P: FloatArray
    q: FloatArray
    G: FloatArray
    h: FloatArray
    A: FloatArray | None = None
    b: FloatArray | None = None
    rows: RowMetadata = field(default=None)  # type: ignore[assignment]
    check_convexity: bool = field(default=True, repr=False)

    def __post_init__(self) -> None:
        P = _as_matrix(self.P, "P", (None, None))
        n = P.shape[0]
        if P.shape != (n, n):
            raise InvalidProblemError(f"P has shape {P.shape}, expected a square (n, n) matrix")
        q = _as_matrix(self.q, "q", (n,))
        G = _as_matrix(np.zeros((0, n)) if self.G is None else self.G, "G", (None, n))
        h = _as_matrix(np.zeros(0) if self.h is None else self.h, "h", (G.shape[0],))
        A, b = self.A, self.b
        if (A is None) != (b is None):
            raise InvalidProblemError("A and b must be given together (or both omitted)")
        if A is not None:
            A = _as_matrix(A, "A", (None, n))
            b = _as_matrix(b, "b", (A.shape[0],))
            if A.shape[0] == 0:
                A = b = None
        if self.check_convexity:
            check_convex(P)
        rows = self.rows if self.rows is not None else RowMetadata.generic(G)
        if rows.m != G.shape[0]:
            raise InvalidProblemError(f"rows describe {rows.m} rows but G has {G.shape[0]}")
        rows = rows.with_structure(G)
        for name, value in (("P", P), ("q", q), ("G", G), ("h", h), ("A", A), ("b", b)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "rows", rows)

    @classmethod
    def trusted(
        cls,
        P: FloatArray,
        q: FloatArray,
        G: FloatArray,
        h: FloatArray,
        A: FloatArray | None,
        b: FloatArray | None,
        rows: RowMetadata,
    ) -> QP:
        """Build a QP from data known to be valid, without any check or copy."""
        qp = object.__new__(cls)
        for name, value in (("P", P), ("q", q), ("G", G), ("h", h), ("A", A), ("b", b)):
            object.__setattr__(qp, name, value)
        object.__setattr__(qp, "rows", rows)
        object.__setattr__(qp, "check_convexity", False)
        return qp

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.P.shape[0]

    @property
    def m(self) -> int:
        """Number of one-sided inequality rows."""
        return self.G.shape[0]

    @property
    def p(self) -> int:
        """Number of equality rows."""
        return 0 if self.A is None else self.A.shape[0]

    def objective(self, x: ArrayLike) -> float:
        """Value of ``½ xᵀPx + qᵀx``."""
        x = np.asarray(x, dtype=float)
        return float(0.5 * x @ self.P @ x + self.q @ x)

    def select_rows(self, keep: ArrayLike) -> QP:
        """The QP with only the inequality rows ``keep`` (boolean mask or indices).

        This is the reduced QP of the paper's Lemma 1: a relaxation of this QP,
        with the same optimum whenever ``keep`` covers the optimal active set.
        """
        index = _row_index(keep, self.m)
        return QP.trusted(
            self.P, self.q, self.G[index], self.h[index], self.A, self.b, self.rows.select(index)
        )

    def violation(self, x: ArrayLike) -> FloatArray:
        """``max(G x - h, 0)`` per row."""
        return np.maximum(self.G @ np.asarray(x, dtype=float) - self.h, 0.0)

    @classmethod
    def from_qpsolvers_problem(cls, path_or_problem: object) -> QP:
        """Load a ``qpsolvers.Problem`` (or its ``.npz`` file); bounds become rows.

        Each finite ``lb``/``ub`` entry becomes a one-sided row ``-z_i <= -lb_i``
        or ``z_i <= ub_i``, appended after ``G``'s rows.
        """
        from tmpc.qpbenchmark import load_problem_arrays

        P, q, G, h, A, b = load_problem_arrays(path_or_problem)
        return cls(P, q, G, h, A, b)


def _row_index(keep: ArrayLike, m: int) -> IntArray:
    keep = np.asarray(keep)
    if keep.dtype == bool:
        if keep.shape != (m,):
            raise InvalidProblemError(f"row mask has shape {keep.shape}, expected ({m},)")
        return np.flatnonzero(keep)
    index = keep.astype(np.int64).ravel()
    if index.size and (index.min() < 0 or index.max() >= m):
        raise InvalidProblemError(
            f"row indices must lie in [0, {m}), got {index.min()}..{index.max()}"
        )
    return index


@dataclass(frozen=True, eq=False)
class ParametricQP:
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
        P = _as_matrix(self.P, "P", (None, None))
        n = P.shape[0]
        if P.shape != (n, n):
            raise InvalidProblemError(f"P has shape {P.shape}, expected a square (n, n) matrix")
        check_convex(P)
        q_theta = _as_matrix(self.q_theta, "q_theta", (n, None))
        d = q_theta.shape[1]
        G = _as_matrix(self.G, "G", (None, n))
        m = G.shape[0]
        values: dict[str, FloatArray | None] = {
            "P": P,
            "G": G,
            "q0": _as_matrix(self.q0, "q0", (n,)),
            "q_theta": q_theta,
            "h0": _as_matrix(self.h0, "h0", (m,)),
            "h_theta": _as_matrix(self.h_theta, "h_theta", (m, d)),
            "A": None,
            "b0": None,
            "b_theta": None,
        }
        if self.A is not None:
            A = _as_matrix(self.A, "A", (None, n))
            p = A.shape[0]
            values["A"] = A
            values["b0"] = _as_matrix(np.zeros(p) if self.b0 is None else self.b0, "b0", (p,))
            values["b_theta"] = _as_matrix(
                np.zeros((p, d)) if self.b_theta is None else self.b_theta, "b_theta", (p, d)
            )
        for name, value in values.items():
            object.__setattr__(self, name, value)
        rows = self.rows if self.rows is not None else RowMetadata.generic(G)
        if rows.m != m:
            raise InvalidProblemError(f"rows describe {rows.m} rows but G has {m}")
        object.__setattr__(self, "rows", rows.with_structure(G))

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.P.shape[0]

    @property
    def m(self) -> int:
        """Number of one-sided inequality rows."""
        return self.G.shape[0]

    @property
    def p(self) -> int:
        """Number of equality rows."""
        return 0 if self.A is None else self.A.shape[0]

    @property
    def n_params(self) -> int:
        """Dimension ``d`` of θ."""
        return self.q_theta.shape[1]

    def check_theta(self, theta: ArrayLike) -> FloatArray:
        """θ as a float array of shape ``(d,)`` or ``(k, d)``, or a clear error."""
        try:
            array = np.asarray(theta, dtype=float)
        except (TypeError, ValueError) as error:
            raise InvalidParameterError(f"θ is not numeric: {error}") from error
        d = self.n_params
        if array.ndim not in (1, 2) or array.shape[-1] != d:
            raise InvalidParameterError(
                f"θ has shape {array.shape}; {self.name} expects ({d},) or (k, {d})"
            )
        if not np.isfinite(array).all():
            bad = np.argwhere(~np.isfinite(np.atleast_2d(array)))[0]
            raise InvalidParameterError(
                f"θ has NaN or infinite entries (first at {tuple(int(i) for i in bad)}); "
                "an MPC parameter (state, reference) must be finite"
            )
        return array

    def linear_terms(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """``(q, h, b)`` for θ of shape ``(d,)`` or, vectorised, ``(k, d)``.

        One product with the stacked map ``[Q_θ; H_θ; B_θ]`` (built once);
        ``q``, ``h`` and ``b`` are views into its result.
        """
        theta = self.check_theta(theta)
        offset, stacked = self._stacked
        values = offset + stacked @ theta if theta.ndim == 1 else offset + theta @ stacked.T
        n, m = self.n, self.m
        q, h = values[..., :n], values[..., n : n + m]
        return q, h, (values[..., n + m :] if self.A is not None else None)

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
        q, h, b = self.linear_terms(np.atleast_2d(np.asarray(theta, dtype=float)))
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
        M = np.asarray(matrix, dtype=float)
        if M.ndim != 2 or M.shape[0] != self.n_params:
            raise InvalidProblemError(
                f"compose: matrix has shape {M.shape}, expected ({self.n_params}, d_new)"
            )
        c = np.zeros(self.n_params) if offset is None else np.asarray(offset, dtype=float)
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
