"""Tests of active-set polishing (tmpc.qp.polish) on QPs with known optima."""

from __future__ import annotations

import numpy as np

from tmpc.qp.certificate import Tolerances, certify
from tmpc.qp.polish import ambiguous_rows, polish
from tmpc.qp.program import QP
from tmpc.solvers import Solution

#: Loose dual and gap bounds, as an interior-point answer may just meet them.
LOOSE = Tolerances(primal=1e-6, dual=1e-3, gap=1e-3, relative=0.0, active=1e-6, strong=1e-6)


def answer(qp: QP, x: list[float], y: list[float]) -> Solution:
    """A certified but inexact answer, as an interior-point solver returns it."""
    solution = Solution(np.array(x), np.array(y), None, "optimal", "ipm", raw_status="solved")
    solution.certificate = certify(qp, solution.x, solution.y, LOOSE)  # type: ignore[arg-type]
    assert solution.certificate.optimal
    return solution


def test_polish_makes_the_active_row_exact() -> None:
    # min ½z² - 2z  s.t.  z <= 1, -z <= 5:  z* = 1, y* = (1, 0)
    qp = QP(np.eye(1), np.array([-2.0]), np.array([[1.0], [-1.0]]), np.array([1.0, 5.0]))
    inexact = answer(qp, [1 - 1e-4], [1.0, 2e-6])  # spurious tiny dual on the far row
    assert ambiguous_rows(inexact.certificate).tolist() == [True, True]  # type: ignore[arg-type]
    polished = polish(qp, inexact)
    assert polished is not None and polished.certificate is not None
    np.testing.assert_allclose(polished.x, [1.0], atol=1e-12)
    np.testing.assert_allclose(polished.y, [1.0, 0.0], atol=1e-12)
    assert polished.certificate.active.tolist() == [True, False]
    assert polished.raw_status == "solved; polished" and inexact.x[0] == 1 - 1e-4  # copy


def test_polish_leaves_unambiguous_answers_alone() -> None:
    qp = QP(np.eye(2), np.array([-2.0, 0.0]), np.array([[1.0, 0.0]]), np.array([1.0]))
    exact = answer(qp, [1.0, 0.0], [1.0])
    assert polish(qp, exact) is None


def test_polish_two_active_rows() -> None:
    # min ½‖z‖² - 2z₀ - 2z₁ s.t. z₀ <= 1, z₁ <= 1: z* = (1, 1), y* = (1, 1)
    qp = QP(np.eye(2), np.array([-2.0, -2.0]), np.eye(2), np.array([1.0, 1.0]))
    inexact = answer(qp, [1 - 1e-4, 1 - 2e-4], [1.0, 1.0 - 1e-4])
    polished = polish(qp, inexact)
    assert polished is not None
    np.testing.assert_allclose(polished.x, [1.0, 1.0], atol=1e-12)


def test_polish_gives_up_without_iterations() -> None:
    qp = QP(np.eye(1), np.array([-2.0]), np.array([[1.0]]), np.array([1.0]))
    assert polish(qp, answer(qp, [1 - 1e-4], [1.0]), max_iterations=0) is None
