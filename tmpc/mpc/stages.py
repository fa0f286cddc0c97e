"""The inequality rows of one MPC stage, before condensing (used by :mod:`tmpc.mpc.linear_mpc`).

A stage's rows read ``Sx x_k + Su u_k <= e``; a box on ``x_k`` or ``u_k`` gives
one row per finite side, upper side first, and the two sides of one quantity
are recorded as a pair so that the two-sided form (and the labels) can join
them again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["StageRows", "box_rows", "concat_rows"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StageRows:
    """The one-sided inequality rows of one stage, before condensing.

    Row ``i`` reads ``Sx[i] x_k + Su[i] u_k <= e[i]``.

    Attributes
    ----------
    stage:
        The stage ``k``.
    Sx, Su, e:
        ``(r, nx)``, ``(r, nu)``, ``(r,)``.
    quantity:
        ``r`` names of the limited quantities.
    side:
        ``(r,)``: ``+1`` upper side, ``-1`` lower side, ``0`` one-sided.
    pair:
        ``(r,)`` index *within this stage* of the other side, ``-1`` when none.
    """

    stage: int
    Sx: FloatArray
    Su: FloatArray
    e: FloatArray
    quantity: tuple[str, ...]
    side: NDArray[np.int64]
    pair: NDArray[np.int64]


def box_rows(
    stage: int, lower: FloatArray | None, upper: FloatArray | None, names: tuple[str, ...],
    on_state: bool, nx: int, nu: int,
) -> StageRows:  # fmt: skip
    """Rows ``±x_i <= ±limit`` of a box on ``x_k`` or ``u_k`` (upper first, no infinite side)."""
    size = len(names)
    up = np.full(size, np.inf) if upper is None else upper
    lo = np.full(size, -np.inf) if lower is None else lower
    rows, limits, quantity, side, pair = [], [], [], [], []
    for i in range(size):
        both = bool(np.isfinite(up[i]) and np.isfinite(lo[i]))
        for sign, limit in ((1.0, up[i]), (-1.0, -lo[i])):
            if np.isfinite(limit):
                rows.append(sign * np.eye(size)[i])
                limits.append(limit)
                quantity.append(names[i])
                side.append(int(sign) if both else 0)
                pair.append(len(rows) - 1 + int(sign) if both else -1)
    S = np.array(rows, dtype=float).reshape(len(rows), size)
    zero = np.zeros((len(rows), nu if on_state else nx))
    return StageRows(
        stage, S if on_state else zero, zero if on_state else S, np.array(limits, dtype=float),
        tuple(quantity), np.array(side, dtype=np.int64), np.array(pair, dtype=np.int64),
    )  # fmt: skip


def concat_rows(stage: int, parts: list[StageRows], nx: int, nu: int) -> StageRows:
    """One block of rows from consecutive blocks (pair indices shifted)."""
    offsets = np.cumsum([0] + [len(p.e) for p in parts])
    return StageRows(
        stage,
        np.vstack([np.zeros((0, nx))] + [p.Sx for p in parts]),
        np.vstack([np.zeros((0, nu))] + [p.Su for p in parts]),
        np.concatenate([np.zeros(0)] + [p.e for p in parts]),
        tuple(name for p in parts for name in p.quantity),
        np.concatenate([np.zeros(0, np.int64)] + [p.side for p in parts]),
        np.concatenate(
            [np.zeros(0, np.int64)]
            + [np.where(p.pair >= 0, p.pair + o, -1) for p, o in zip(parts, offsets, strict=False)]
        ),
    )
