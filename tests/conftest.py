"""Shared fixtures: tiny named QPs whose optimum is known in closed form.

Each :class:`NamedQP` carries the problem, its optimal ``x`` and the (unique)
optimal duals, worked out by hand in the comments. ``named_qp`` is
parametrised over all of them; ``infeasible_qp`` and ``unbounded_qp`` are the
two instances without an optimum. BLAS is pinned to one thread for the whole
session: the test machines are small and shared.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from tmpc.qp.program import QP


@dataclass(frozen=True)
class NamedQP:
    """A QP with its known optimum.

    Attributes
    ----------
    name:
        Fixture name (also a key of ``tmpc.solvers.CONFORMANCE_EXCEPTIONS``).
    qp:
        The problem.
    x, y, y_eq:
        Its optimal primal point and duals (``y_eq`` ``None`` without equalities).
    independent:
        True when the optimal active rows (and ``A``) are linearly independent,
        so that the KKT solver can reproduce the optimum from the active set.
    """

    name: str
    qp: QP
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    y_eq: NDArray[np.float64] | None = None
    independent: bool = True

    @property
    def active(self) -> NDArray[np.bool_]:
        """The optimal active set (rows with zero slack)."""
        return np.abs(self.qp.h - self.qp.G @ self.x) <= 1e-12


def _box() -> NamedQP:
    # min ½|x|² - cᵀx, -1 <= x <= 1, c = (2, -3, 0.5): x = clip(c) = (1, -1, 0.5);
    # stationarity x - c + Gᵀy = 0: upper row of x0 has y = 1, lower row of x1 y = 2.
    c = np.array([2.0, -3.0, 0.5])
    G = np.vstack([np.eye(3), -np.eye(3)])
    y = np.array([1.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    return NamedQP("box", QP(np.eye(3), -c, G, np.ones(6)), np.array([1.0, -1.0, 0.5]), y)


def _two_sided_rows() -> NamedQP:
    # min ½|x - c|², c = (2, 1), -1 <= x0 + x1 <= 1, -2 <= x0 - x1 <= 2: projection on
    # x0 + x1 = 1 gives x = c - t(1, 1), t = 1, x = (1, 0) with x0 - x1 = 1 inside; y = t.
    row = np.array([[1.0, 1.0], [1.0, -1.0]])
    G = np.vstack([row, -row])
    h = np.array([1.0, 2.0, 1.0, 2.0])
    x = np.array([1.0, 0.0])
    return NamedQP("two_sided_rows", QP(np.eye(2), -np.array([2.0, 1.0]), G, h), x,
                   np.array([1.0, 0.0, 0.0, 0.0]))  # fmt: skip


def _equality() -> NamedQP:
    # min ½|x|², x0 + x1 + x2 = 3, x2 <= 0.5: x = (1.25, 1.25, 0.5);
    # x0 + ν = 0 gives ν = -1.25, and x2 + ν + y = 0 gives y = 0.75.
    qp = QP(np.eye(3), np.zeros(3), np.array([[0.0, 0.0, 1.0]]), np.array([0.5]),
            np.ones((1, 3)), np.array([3.0]))  # fmt: skip
    return NamedQP("equality", qp, np.array([1.25, 1.25, 0.5]), np.array([0.75]),
                   np.array([-1.25]))  # fmt: skip


def _degenerate() -> NamedQP:
    # min ½|x - c|², c = (2, 0), x0 <= 1 (strongly active, y = 1), x1 <= 0 (weakly active:
    # the unconstrained optimum in x1 lies on it, y = 0), x0 + x1 <= 3 inactive.
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    qp = QP(np.eye(2), -np.array([2.0, 0.0]), G, np.array([1.0, 0.0, 3.0]))
    return NamedQP("degenerate", qp, np.array([1.0, 0.0]), np.array([1.0, 0.0, 0.0]))


def _unconstrained() -> NamedQP:
    # min ½xᵀPx - (1, 1)ᵀx, P = [[2, 1], [1, 2]]: x = P⁻¹(1, 1) = (1/3, 1/3); no rows.
    P = np.array([[2.0, 1.0], [1.0, 2.0]])
    qp = QP(P, -np.ones(2), np.zeros((0, 2)), np.zeros(0))
    return NamedQP("unconstrained", qp, np.full(2, 1.0 / 3.0), np.zeros(0))


def _flat_direction() -> NamedQP:
    # P = diag(0, 1) is singular: min x0 + ½x1² - x1, -1 <= x0 <= 2, x1 <= 0.5, x0 + x1 <= 3.
    # x0 runs down its flat direction to -1 (lower row, y = 1); x1 = 0.5 (x1 - 1 + y = 0, y = 0.5).
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    qp = QP(np.diag([0.0, 1.0]), np.array([1.0, -1.0]), G, np.array([2.0, 1.0, 0.5, 3.0]))
    return NamedQP("flat_direction", qp, np.array([-1.0, 0.5]), np.array([0.0, 1.0, 0.5, 0.0]))


def _lp() -> NamedQP:
    # P = 0: max x0 + x1 s.t. x0 + 2x1 <= 4, 3x0 + x1 <= 6, x >= 0. The vertex x = (1.6, 1.2);
    # y1 + 3y2 = 1 and 2y1 + y2 = 1 give y = (0.4, 0.2).
    G = np.array([[1.0, 2.0], [3.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    qp = QP(np.zeros((2, 2)), -np.ones(2), G, np.array([4.0, 6.0, 0.0, 0.0]))
    return NamedQP("lp", qp, np.array([1.6, 1.2]), np.array([0.4, 0.2, 0.0, 0.0]))


NAMED_QPS: dict[str, NamedQP] = {
    item.name: item
    for item in (
        _box(),
        _two_sided_rows(),
        _equality(),
        _degenerate(),
        _unconstrained(),
        _flat_direction(),
        _lp(),
    )
}


@pytest.fixture(params=sorted(NAMED_QPS))
def named_qp(request: pytest.FixtureRequest) -> NamedQP:
    """Each tiny QP with a known optimum in turn."""
    return NAMED_QPS[request.param]


@pytest.fixture(scope="session")
def named_qps() -> dict[str, NamedQP]:
    """All tiny QPs with a known optimum, by name."""
    return NAMED_QPS


@pytest.fixture
def infeasible_qp() -> QP:
    """``x0 <= -1`` and ``x0 >= 1``: no feasible point."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    return QP(np.eye(2), np.zeros(2), G, np.array([-1.0, -1.0, 1.0]))


@pytest.fixture
def unbounded_qp() -> QP:
    """``min ½x0² - x1`` with only ``x0 <= 1``: the objective falls without bound in x1."""
    return QP(np.diag([1.0, 0.0]), np.array([0.0, -1.0]), np.array([[1.0, 0.0]]), np.ones(1))


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread() -> Iterator[None]:
    """Pin BLAS to one thread: parallel BLAS on 2 shared cores is slower, and noisy."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield
