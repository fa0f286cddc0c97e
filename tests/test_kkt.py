"""The analytic KKT solver (paper Lemma 2): right sets reproduce the optimum, wrong ones fail."""

from __future__ import annotations

import numpy as np
import pytest

from tmpc.errors import (
    DataNotFoundError,
    InvalidProblemError,
    SingularKKTError,
    WrongActiveSetError,
)
from tmpc.qp.kkt import KKTFactorization, affine_kkt_map, solve_kkt
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.program import QP
from tmpc.solvers import solve


def test_true_active_set_reproduces_the_optimum(named_qp) -> None:
    if not named_qp.independent:
        pytest.skip("dependent active rows")
    result = solve_kkt(named_qp.qp, named_qp.active)
    assert result.optimal and result.rcond > 0
    np.testing.assert_allclose(result.x, named_qp.x, atol=1e-8)
    np.testing.assert_allclose(result.y, named_qp.y, atol=1e-8)
    if named_qp.y_eq is not None:
        np.testing.assert_allclose(result.y_eq, named_qp.y_eq, atol=1e-8)


def test_schur_and_lu_paths(named_qps) -> None:
    definite = named_qps["box"]
    singular = named_qps["flat_direction"]
    rows = definite.qp.G[definite.active]
    assert KKTFactorization(definite.qp.P, rows).method == "schur"
    assert KKTFactorization(singular.qp.P, singular.qp.G[singular.active]).method == "lu"
    # the LU path reproduces the optimum of the singular-Hessian fixture
    result = solve_kkt(singular.qp, singular.active)
    np.testing.assert_allclose(result.x, singular.x, atol=1e-10)


def test_missing_active_row_is_a_violation(named_qps) -> None:
    box = named_qps["box"]
    guess = box.active.copy()
    guess[0] = False  # x0 <= 1 is active at the optimum
    with pytest.raises(WrongActiveSetError, match="inactive rows are violated"):
        solve_kkt(box.qp, guess)
    report = solve_kkt(box.qp, guess, raise_errors=False)
    assert report.status == "wrong_active_set" and report.violated_rows.tolist() == [0]
    assert report.negative_duals.size == 0


def test_extra_active_row_gets_a_negative_multiplier(named_qps) -> None:
    box = named_qps["box"]
    guess = box.active.copy()
    guess[5] = True  # x2 >= -1 held as equality pulls x2 from 0.5 down: multiplier < 0
    with pytest.raises(WrongActiveSetError, match="negative multiplier"):
        solve_kkt(box.qp, guess)
    report = solve_kkt(box.qp, guess, raise_errors=False)
    assert report.negative_duals.tolist() == [5] and not report.optimal
    assert report.y[5] < 0


def test_dependent_active_rows_are_singular() -> None:
    # the row x0 <= 1 twice: its two copies make the KKT matrix singular
    qp = QP(np.eye(2), -np.array([2.0, 0.0]), np.array([[1.0, 0.0], [1.0, 0.0]]), np.ones(2))
    with pytest.raises(SingularKKTError, match="singular or ill-conditioned"):
        solve_kkt(qp, np.array([True, True]))
    report = solve_kkt(qp, np.array([True, True]), raise_errors=False)
    assert report.status == "singular" and report.x is None
    # more equality rows than variables
    three = QP(np.eye(2), np.zeros(2), np.vstack([np.eye(2), np.ones((1, 2))]), np.zeros(3))
    with pytest.raises(SingularKKTError, match="necessarily dependent"):
        solve_kkt(three, np.ones(3, dtype=bool))


def test_ill_conditioned_rows_are_rejected() -> None:
    rows = np.array([[1.0, 0.0], [1.0, 1e-9]])
    qp = QP(np.eye(2), np.zeros(2), rows, np.array([1.0, 1.0]))
    with pytest.raises(SingularKKTError):
        solve_kkt(qp, np.array([True, True]))
    loose = solve_kkt(qp, np.array([True, True]), max_condition=1e30, raise_errors=False)
    assert loose.x is not None


def test_mask_is_checked(named_qps) -> None:
    box = named_qps["box"]
    with pytest.raises(InvalidProblemError, match="boolean mask"):
        solve_kkt(box.qp, np.array([0, 1]))


def test_factorization_is_reusable(named_qps) -> None:
    item = named_qps["equality"]
    qp = item.qp
    rows = np.vstack([qp.G[item.active], qp.A])
    factors = KKTFactorization(qp.P, rows)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, e = rng.standard_normal(qp.n), rng.standard_normal(rows.shape[0])
        x, lam = factors.solve(q, e)
        np.testing.assert_allclose(rows @ x, e, atol=1e-12)
        np.testing.assert_allclose(qp.P @ x + q + rows.T @ lam, 0.0, atol=1e-12)
    # several right-hand sides at once give the same columns
    Q, E = rng.standard_normal((qp.n, 4)), rng.standard_normal((rows.shape[0], 4))
    X, _ = factors.solve(Q, E)
    np.testing.assert_allclose(X[:, 2], factors.solve(Q[:, 2], E[:, 2])[0], atol=1e-12)


def _mpc_problems() -> list[str]:
    from tmpc.qp.qpbenchmark import problem_names

    try:
        names = problem_names()
    except DataNotFoundError:
        return []
    return [n for n in names if n in ("LIPMWALK0", "LIPMWALK5", "WHLIPBAL0", "WHLIPBAL2")]


@pytest.mark.parametrize("problem", _mpc_problems())
def test_true_active_set_on_mpc_problems(problem) -> None:
    from tmpc.qp.qpbenchmark import load_problem

    qp = load_problem(problem)
    full = solve(qp, "daqp")
    assert full.certificate is not None
    result = solve_kkt(qp, full.certificate.active)
    np.testing.assert_allclose(result.x, full.x, atol=1e-8)
    np.testing.assert_allclose(result.y, full.y, atol=1e-8)


def _parametric(item) -> ParametricQP:
    rng = np.random.default_rng(1)
    qp = item.qp
    return ParametricQP(
        qp.P, qp.G, qp.q, 0.1 * rng.standard_normal((qp.n, 2)), qp.h,
        0.1 * rng.standard_normal((qp.m, 2)), qp.A, qp.b,
        None if qp.A is None else 0.1 * rng.standard_normal((qp.p, 2)),
    )  # fmt: skip


@pytest.mark.parametrize("name", ["box", "equality", "two_sided_rows", "flat_direction"])
def test_affine_map_matches_the_kkt_solve(named_qps, name) -> None:
    item = named_qps[name]
    parametric = _parametric(item)
    mapping = affine_kkt_map(parametric, item.active)
    at_zero = mapping.evaluate(np.zeros(2))
    np.testing.assert_allclose(at_zero.x, item.x, atol=1e-10)
    assert at_zero.optimal
    rng = np.random.default_rng(2)
    for theta in rng.standard_normal((5, 2)):
        direct = solve_kkt(parametric.instantiate(theta), item.active, raise_errors=False)
        mapped = mapping.evaluate(theta, raise_errors=False)
        np.testing.assert_allclose(mapped.x, direct.x, atol=1e-10)
        np.testing.assert_allclose(mapped.y, direct.y, atol=1e-10)
        assert mapped.status == direct.status
        assert mapped.violated_rows.tolist() == direct.violated_rows.tolist()


def test_affine_map_detects_a_changed_active_set(named_qps) -> None:
    box = named_qps["box"]
    # θ shifts c: q(θ) = q0 - θ e2, pushing x2 = 0.5 + θ beyond its bound x2 <= 1 for θ > 0.5
    parametric = ParametricQP(
        box.qp.P, box.qp.G, box.qp.q, -np.eye(3)[:, [2]], box.qp.h, np.zeros((6, 1))
    )
    mapping = affine_kkt_map(parametric, box.active)
    assert mapping.evaluate(np.array([0.4])).optimal
    with pytest.raises(WrongActiveSetError):
        mapping.evaluate(np.array([0.6]))
    report = mapping.evaluate(np.array([0.6]), raise_errors=False)
    assert report.violated_rows.tolist() == [2]
    with pytest.raises(InvalidProblemError, match="θ has shape"):
        mapping.evaluate(np.zeros(2))
