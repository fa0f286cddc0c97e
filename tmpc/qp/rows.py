"""Row metadata of one-sided inequality rows ``G z <= h``.

One row is one constraint and one label of the active-set models. A
:class:`RowMetadata` says which MPC stage each row belongs to, which physical
quantity it limits, which rows are the two sides of one two-sided limit
(``pair``, ``side``), and which rows are simple bounds on one variable
(``bound_column``, ``bound_coefficient``, read off ``G`` once by
:meth:`RowMetadata.with_structure`), the structure the solver adapters use to
hand each backend its native form.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidProblemError
from tmpc.qp.kernels import compiled

__all__ = ["RowMetadata", "bound_structure", "find_row_pairs"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class RowMetadata:
    """Description of the one-sided inequality rows ``G z <= h`` of a QP.

    Attributes
    ----------
    stage:
        ``(m,)`` integers: the MPC stage ``k`` the row constrains (``-1`` when
        the row belongs to no stage).
    quantity:
        ``m`` short names of the limited physical quantity, e.g. ``"u[2]"``,
        ``"x[5]"`` or ``"tau[l_leg_hpx]"``.
    side:
        ``(m,)`` integers: ``+1`` for the upper side of a two-sided limit,
        ``-1`` for the lower side (the negated row), ``0`` for a row with no
        partner.
    pair:
        ``(m,)`` integers: index of the row that is the other side of the same
        two-sided limit, ``-1`` when there is none.
    bound_column:
        ``(m,)`` integers: for a row with a single non-zero (a simple bound on
        one variable), that variable's index; ``-1`` for a general row. At most
        one row per (variable, sign) is marked. Filled from ``G`` by
        :meth:`with_structure` (QP and ParametricQP do it), ``None`` until then.
    bound_coefficient:
        ``(m,)`` the non-zero of each simple-bound row (``1`` for general rows).
    """

    stage: IntArray
    quantity: tuple[str, ...]
    side: IntArray
    pair: IntArray
    bound_column: IntArray | None = None
    bound_coefficient: FloatArray | None = None

    def __post_init__(self) -> None:
        m = len(self.quantity)
        for name in ("stage", "side", "pair", "bound_column", "bound_coefficient"):
            if getattr(self, name) is None:
                continue
            dtype = float if name == "bound_coefficient" else np.int64
            value = np.asarray(getattr(self, name), dtype=dtype)
            if value.shape != (m,):
                raise InvalidProblemError(
                    f"RowMetadata.{name} has shape {value.shape}, expected ({m},) "
                    "(one entry per row, like `quantity`)"
                )
            object.__setattr__(self, name, value)

    def with_structure(self, G: FloatArray) -> RowMetadata:
        """This metadata with :attr:`bound_column` / :attr:`bound_coefficient` read off ``G``."""
        if self.bound_column is not None:
            return self
        column, coefficient = bound_structure(G)
        return RowMetadata(self.stage, self.quantity, self.side, self.pair, column, coefficient)

    @property
    def m(self) -> int:
        """Number of rows."""
        return len(self.quantity)

    @classmethod
    def generic(cls, G: ArrayLike, stage: ArrayLike | None = None) -> RowMetadata:
        """Metadata for rows that carry no physical meaning: ``"row[i]"``.

        Two-sided pairs are found from ``G`` by :func:`find_row_pairs`.
        """
        G = np.asarray(G, dtype=float)
        m = G.shape[0]
        pair = find_row_pairs(G)
        side = np.where(pair < 0, 0, np.where(np.arange(m) < pair, 1, -1))
        stage_arr = np.full(m, -1) if stage is None else np.asarray(stage)
        return cls(stage_arr, tuple(f"row[{i}]" for i in range(m)), side, pair)

    def select(self, rows: IntArray) -> RowMetadata:
        """Metadata of the sub-QP that keeps ``rows`` (indices, in that order).

        Built without validation (the arrays are consistent by construction),
        by one pass of the compiled kernel when the row structure is known:
        this runs once per reduced QP on the execution loop's hot path.
        """
        rows = np.asarray(rows, dtype=np.int64)
        kernels = compiled()
        if kernels is None or self.bound_column is None or self.bound_coefficient is None:
            return self.select_numpy(rows)
        stage, side, pair, column, coefficient = kernels.select_rows(
            rows, self.stage, self.side, self.pair, self.bound_column, self.bound_coefficient
        )
        return _unchecked_rows(stage, _pick(self.quantity, rows), side, pair, column, coefficient)

    def select_numpy(self, rows: IntArray) -> RowMetadata:
        """:meth:`select` in NumPy (the reference of the C++ kernel)."""
        rows = np.asarray(rows, dtype=np.int64)
        position = np.full(self.m, -1, dtype=np.int64)
        position[rows] = np.arange(rows.size)
        old_pair = self.pair[rows]
        new_pair = np.where(old_pair >= 0, position[np.maximum(old_pair, 0)], -1)
        return _unchecked_rows(
            self.stage[rows],
            _pick(self.quantity, rows),
            np.where(new_pair >= 0, self.side[rows], 0),
            new_pair,
            None if self.bound_column is None else self.bound_column[rows],
            None if self.bound_coefficient is None else self.bound_coefficient[rows],
        )

    def label(self, row: int) -> str:
        """Human-readable name of one row, e.g. ``"u[2] upper @k=3"``."""
        side = {1: " upper", -1: " lower", 0: ""}[int(self.side[row])]
        stage = f" @k={self.stage[row]}" if self.stage[row] >= 0 else ""
        return f"{self.quantity[row]}{side}{stage}"


def _unchecked_rows(
    stage: IntArray,
    quantity: tuple[str, ...],
    side: IntArray,
    pair: IntArray,
    bound_column: IntArray | None,
    bound_coefficient: FloatArray | None,
) -> RowMetadata:
    """A RowMetadata from arrays already known to be consistent (no validation)."""
    rows = object.__new__(RowMetadata)
    for name, value in (
        ("stage", stage), ("quantity", quantity), ("side", side), ("pair", pair),
        ("bound_column", bound_column), ("bound_coefficient", bound_coefficient),
    ):  # fmt: skip
        object.__setattr__(rows, name, value)
    return rows


def _pick(names: tuple[str, ...], rows: IntArray) -> tuple[str, ...]:
    if rows.size == 0:
        return ()
    if rows.size == 1:
        return (names[int(rows[0])],)
    return operator.itemgetter(*rows.tolist())(names)


def bound_structure(G: ArrayLike) -> tuple[IntArray, FloatArray]:
    """Per row of ``G``: the variable a simple-bound row limits (``-1`` otherwise), its coefficient.

    A row is a simple bound when it has exactly one non-zero. When several rows
    bound the same variable from the same side, only the first is marked (the
    others stay general rows), so each (variable, side) has at most one bound.
    """
    G = np.asarray(G, dtype=float)
    m = G.shape[0]
    column = np.full(m, -1, dtype=np.int64)
    coefficient = np.ones(m)
    if m == 0 or G.shape[1] == 0:
        return column, coefficient
    candidate = np.flatnonzero(np.count_nonzero(G, axis=1) == 1)
    if candidate.size:
        variable = np.argmax(np.abs(G[candidate]), axis=1)
        value = G[candidate, variable]
        _, first = np.unique(variable * 2 + (value > 0), return_index=True)
        column[candidate[first]] = variable[first]
        coefficient[candidate[first]] = value[first]
    return column, coefficient


def find_row_pairs(G: ArrayLike, rtol: float = 1e-12) -> IntArray:
    """Index of each row's negation in ``G`` (``-1`` when it has none).

    Rows ``i`` and ``j`` pair up when ``G[j] == -G[i]`` to ``rtol`` relative to
    the row's largest entry. A row pairs with at most one other row.
    """
    G = np.asarray(G, dtype=float)
    m = G.shape[0]
    pair = np.full(m, -1, dtype=np.int64)
    scale = np.maximum(np.abs(G).max(axis=1, initial=0.0), np.finfo(float).tiny)
    keys = np.round(G / scale[:, None] / max(rtol, 1e-15) ** 0.5) + 0.0 if m else G
    seen: dict[bytes, list[int]] = {}
    for i in range(m):
        seen.setdefault(keys[i].tobytes(), []).append(i)
    for i in range(m):
        if pair[i] >= 0:
            continue
        for j in seen.get((-keys[i] + 0.0).tobytes(), []):
            if j != i and pair[j] < 0 and np.allclose(G[j], -G[i], rtol=0, atol=rtol * scale[i]):
                pair[i], pair[j] = j, i
                break
    return pair
