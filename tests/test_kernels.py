"""The compiled hot-path kernels agree with their NumPy reference implementations."""

from __future__ import annotations

import numpy as np
import pytest

import tmpc.robots
from tmpc.errors import InvalidProblemError
from tmpc.qp.certificate import _residuals_numpy, certify
from tmpc.qp.kernels import AVAILABLE, compiled
from tmpc.qp.program import QP
from tmpc.qp.qpbenchmark import load_problem, problem_names
from tmpc.qp.twosided import to_two_sided, to_two_sided_numpy

pytestmark = pytest.mark.skipif(not AVAILABLE, reason="tmpc.qp._kernels is not built")


def sample_qps() -> list[QP]:
    """The 62 conformance problems, robot QPs, and random row subsets of both."""
    rng = np.random.default_rng(0)
    qps = [load_problem(name) for name in problem_names()[::4]]
    for name in ("upkie", "crazyflie", "atlas"):
        robot = tmpc.robots.load(name)
        qps += [robot.qp.instantiate(theta) for theta in robot.sample(2, seed=3)]
    return qps + [qp.select_rows(rng.random(qp.m) < rng.random()) for qp in list(qps)]


QPS = sample_qps()


@pytest.mark.parametrize("index", range(len(QPS)))
def test_kkt_residuals_match_numpy(index: int) -> None:
    qp = QPS[index]
    rng = np.random.default_rng(index)
    x, y = rng.normal(size=qp.n), np.abs(rng.normal(size=qp.m))
    y_eq = rng.normal(size=qp.p) if qp.p else None
    kernel = compiled().kkt_residuals(qp.P, qp.q, qp.G, qp.h, x, y, qp.A, qp.b, y_eq)
    reference = _residuals_numpy(qp, x, y, y_eq)
    np.testing.assert_allclose(kernel[0], reference[0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(kernel[1:], reference[1:], rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("index", range(len(QPS)))
def test_two_sided_form_and_row_selection_match_numpy(index: int) -> None:
    qp = QPS[index]
    rng = np.random.default_rng(index)
    kernel, reference = to_two_sided(qp), to_two_sided_numpy(qp)
    for name in ("upper", "lower", "C", "constraint", "side", "scale"):
        np.testing.assert_array_equal(getattr(kernel, name), getattr(reference, name))
    assert kernel.n_bounds == reference.n_bounds
    signed = rng.normal(size=kernel.upper.size)
    np.testing.assert_array_equal(kernel.row_duals(signed), reference.row_duals(signed))
    active = rng.random(qp.m) < 0.3
    np.testing.assert_array_equal(kernel.working_set(active), reference.working_set(active))
    rows = np.sort(rng.choice(qp.m, size=qp.m // 2, replace=False))
    fast, slow = qp.rows.select(rows), qp.rows.select_numpy(rows)
    for name in ("stage", "side", "pair", "bound_column", "bound_coefficient"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert tuple(fast.quantity) == tuple(slow.quantity)


def test_certify_rejects_non_finite_candidates() -> None:
    qp = QPS[0]
    x = np.zeros(qp.n)
    x[0] = np.nan
    with pytest.raises(InvalidProblemError, match="NaN"):
        certify(qp, x, np.zeros(qp.m))
