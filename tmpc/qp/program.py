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

The parametric family an MPC controller solves is :class:`tmpc.qp.parametric.ParametricQP`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidProblemError, NonConvexError, TmpcError
from tmpc.qp.rows import RowMetadata

__all__ = ["QP", "QPBase", "as_matrix", "check_convex", "check_variables", "real_array"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_FLOAT64 = np.dtype(np.float64)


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


def real_array(
    value: ArrayLike | None,
    name: str,
    error: type[TmpcError] = InvalidProblemError,
    *,
    copy: bool = False,
) -> FloatArray:
    """``value`` as a float64 array, or ``error`` naming ``name``.

    Rejects what NumPy would convert badly: complex data (whose imaginary part
    a float cast silently drops) and entries that are not numbers. A float64
    array is returned as is unless ``copy``.
    """
    if type(value) is np.ndarray and value.dtype is _FLOAT64:  # the common, valid case
        return np.array(value) if copy else value  # np.array keeps the memory layout
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise error(
            f"{name} is not a numeric array ({exc}): {name} must hold real numbers"
        ) from exc
    if np.iscomplexobj(raw):
        raise error(
            f"{name} is complex ({raw.dtype}); tmpc's QPs are real: pass the real data "
            f"(e.g. {name}.real after checking that the imaginary part is zero)"
        )
    try:
        return np.array(raw, dtype=float) if copy else np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(
            f"{name} is not a numeric array ({exc}): {name} must hold real numbers"
        ) from exc


def check_variables(n: int, what: str = "QP") -> None:
    """Raise :class:`InvalidProblemError` unless the problem has decision variables (n >= 1)."""
    if n == 0:
        raise InvalidProblemError(
            f"P has shape (0, 0): the {what} has no decision variables (n = 0), so there is "
            "nothing to optimise and the solvers disagree on what to return; give P at least "
            "one row and column (or drop the empty problem before solving it)"
        )


def as_matrix(value: ArrayLike | None, name: str, shape: tuple[int | None, ...]) -> FloatArray:
    array = real_array(value, name, copy=True)  # always a copy: QPs do not alias user data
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


class QPBase:
    """What :class:`QP` and :class:`~tmpc.qp.parametric.ParametricQP` share.

    The fixed matrices ``P``, ``G`` and ``A``, the sizes they give, and the
    checks of ``P`` and of the row metadata that both constructors run.
    """

    P: FloatArray
    G: FloatArray
    A: FloatArray | None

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

    @staticmethod
    def _square_hessian(value: ArrayLike, what: str) -> FloatArray:
        """``value`` as a copied square float array with ``n >= 1``, or InvalidProblemError."""
        P = as_matrix(value, "P", (None, None))
        n = P.shape[0]
        if P.shape != (n, n):
            raise InvalidProblemError(f"P has shape {P.shape}, expected a square (n, n) matrix")
        check_variables(n, what)
        return P

    @staticmethod
    def _structured_rows(rows: RowMetadata | None, G: FloatArray) -> RowMetadata:
        """The metadata of ``G``'s rows (generic names when ``None``), with their pairs."""
        rows = rows if rows is not None else RowMetadata.generic(G)
        if rows.m != G.shape[0]:
            raise InvalidProblemError(f"rows describe {rows.m} rows but G has {G.shape[0]}")
        return rows.with_structure(G)


@dataclass(frozen=True, eq=False)
class QP(QPBase):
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
        P = self._square_hessian(self.P, "QP")
        n = P.shape[0]
        q = as_matrix(self.q, "q", (n,))
        G = as_matrix(np.zeros((0, n)) if self.G is None else self.G, "G", (None, n))
        h = as_matrix(np.zeros(0) if self.h is None else self.h, "h", (G.shape[0],))
        A, b = self.A, self.b
        if (A is None) != (b is None):
            raise InvalidProblemError("A and b must be given together (or both omitted)")
        if A is not None:
            A = as_matrix(A, "A", (None, n))
            b = as_matrix(b, "b", (A.shape[0],))
            if A.shape[0] == 0:
                A = b = None
        if self.check_convexity:
            check_convex(P)
        rows = self._structured_rows(self.rows, G)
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
