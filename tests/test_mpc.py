"""LinearMPC: condensed and sparse QPs agree with each other and with cvxpy."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from tmpc.errors import InvalidParameterError, InvalidProblemError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.mpc.lqr import lqr
from tmpc.qp.certificate import certify
from tmpc.qp.program import QP
from tmpc.solvers.daqp_ import DaqpAdapter


def solve_daqp(qp: QP) -> tuple[np.ndarray, np.ndarray]:
    """Primal solution and active mask of ``qp``, certified."""
    adapter = DaqpAdapter()
    solution = adapter.solve(qp, None, dict(adapter.default_settings))
    assert solution.status == "optimal"
    assert solution.x is not None
    certificate = certify(qp, solution.x, solution.y, "default", y_eq=solution.y_eq)
    assert certificate.optimal, certificate.failures()
    return solution.x, certificate.active


def small_mpc(horizon: int = 5) -> LinearMPC:
    """3 states, 2 inputs, boxes with infinite sides, two polytopic rows."""
    dt = 0.1
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt], [0.0, 0.0, 0.9]])
    B = np.array([[0.0, 0.0], [dt, 0.0], [0.0, dt]])
    return LinearMPC(
        A,
        B,
        Q=np.diag([10.0, 1.0, 0.5]),
        R=np.diag([0.1, 0.2]),
        horizon=horizon,
        P=np.diag([20.0, 2.0, 1.0]),
        state_lower=np.array([-1.0, -np.inf, -0.5]),
        state_upper=np.array([1.0, 0.8, np.inf]),
        input_lower=np.array([-1.0, -2.0]),
        input_upper=np.array([1.0, 2.0]),
        C=np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        D=np.array([[0.0, 0.0], [0.0, 1.0]]),
        e=np.array([1.2, 0.6]),
        constraint_names=("pos+vel", "acc+u1"),
    )


def cvxpy_inputs(mpc: LinearMPC, x0: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The same MPC written directly in cvxpy (states and inputs as variables)."""
    N, nx, nu = mpc.horizon, mpc.nx, mpc.nu
    x = cp.Variable((N + 1, nx))
    u = cp.Variable((N, nu))
    cost = 0
    constraints = [x[0] == x0]
    for k in range(N):
        constraints.append(x[k + 1] == mpc.A @ x[k] + mpc.B @ u[k])
        cost += 0.5 * cp.quad_form(u[k], mpc.R)
        if k >= 1:
            cost += 0.5 * cp.quad_form(x[k] - ref[k - 1], mpc.Q)
        constraints += [u[k] <= mpc.input_upper, u[k] >= mpc.input_lower]
        rows = mpc.C @ x[k] + mpc.D @ u[k]
        if k == 0:  # rows with D = 0 are dropped at k = 0 (x0 is given)
            constraints.append(rows[1] <= mpc.e[1])
        else:
            constraints.append(rows <= mpc.e)
    for k in range(1, N + 1):
        constraints += [x[k, 0] <= 1.0, x[k, 0] >= -1.0, x[k, 1] <= 0.8, x[k, 2] >= -0.5]
    cost += 0.5 * cp.quad_form(x[N] - ref[N - 1], mpc.P)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert problem.status == cp.OPTIMAL
    return np.asarray(u.value)


CASES = [
    (np.array([0.5, 0.7, 0.0]), np.zeros(3)),
    (np.array([-0.9, 0.5, -0.4]), np.array([0.3, 0.0, 0.0])),
    (np.array([0.5, 0.6, 0.3]), np.array([-0.8, 0.0, 0.1])),
]


@pytest.mark.parametrize(("x0", "target"), CASES)
def test_condensed_sparse_and_cvxpy_agree(x0: np.ndarray, target: np.ndarray) -> None:
    mpc = small_mpc()
    rng = np.random.default_rng(0)
    ref = target + 0.05 * rng.normal(size=(mpc.horizon, mpc.nx))
    theta = mpc.theta(x0, ref)
    z_condensed, active_condensed = solve_daqp(mpc.condensed().instantiate(theta))
    z_sparse, active_sparse = solve_daqp(mpc.sparse().instantiate(theta))
    u_cvxpy = cvxpy_inputs(mpc, x0, ref)
    np.testing.assert_allclose(mpc.inputs(z_condensed), mpc.inputs(z_sparse), atol=1e-7)
    np.testing.assert_allclose(mpc.inputs(z_condensed), u_cvxpy, atol=1e-5)
    np.testing.assert_array_equal(active_condensed, active_sparse)
    # the sparse states are the predicted states of the condensed inputs
    states = mpc.predict(x0, mpc.inputs(z_condensed))
    np.testing.assert_allclose(z_sparse[mpc.horizon * mpc.nu :], states[1:].ravel(), atol=1e-7)


def test_cases_activate_constraints() -> None:
    mpc = small_mpc()
    counts = [solve_daqp(mpc.condensed().instantiate(mpc.theta(x0, t)))[1].sum() for x0, t in CASES]
    assert min(counts) >= 1  # the agreement tests above exercise active rows


def test_row_metadata() -> None:
    mpc = small_mpc(horizon=3)
    rows = mpc.rows()
    # k = 0: 4 input rows + 1 polytopic row (the D = 0 row dropped);
    # k = 1, 2: 4 state rows (x0 two-sided, x1 upper, x2 lower) + 4 input + 2 polytopic;
    # k = 3: 4 state rows.
    assert rows.m == 5 + 10 + 10 + 4
    assert rows.quantity[:5] == ("u[0]", "u[0]", "u[1]", "u[1]", "acc+u1")
    assert rows.quantity[5:15] == (
        "x[0]", "x[0]", "x[1]", "x[2]", "u[0]", "u[0]", "u[1]", "u[1]", "pos+vel", "acc+u1",
    )  # fmt: skip
    np.testing.assert_array_equal(rows.stage, [0] * 5 + [1] * 10 + [2] * 10 + [3] * 4)
    np.testing.assert_array_equal(rows.side[5:15], [1, -1, 0, 0, 1, -1, 1, -1, 0, 0])
    np.testing.assert_array_equal(rows.pair[5:15], [6, 5, -1, -1, 10, 9, 12, 11, -1, -1])
    qp = mpc.condensed()
    for i in np.flatnonzero(rows.pair >= 0):
        np.testing.assert_allclose(qp.G[i], -qp.G[rows.pair[i]])
        assert rows.side[i] == -rows.side[rows.pair[i]]
    assert rows.label(5) == "x[0] upper @k=1"
    assert mpc.sparse().rows is not None and mpc.sparse().m == rows.m


def test_prediction_matrices_match_rollout() -> None:
    mpc = small_mpc(horizon=4)
    rng = np.random.default_rng(1)
    x0, U = rng.normal(size=3), rng.normal(size=(4, 2))
    Phi, Psi = mpc.prediction_matrices()
    np.testing.assert_allclose(Phi @ x0 + Psi @ U.ravel(), mpc.predict(x0, U)[1:].ravel())


def test_parametric_maps_are_affine_in_theta() -> None:
    mpc = small_mpc()
    qp = mpc.condensed()
    assert qp.n == mpc.horizon * mpc.nu and qp.n_params == (mpc.horizon + 1) * mpc.nx
    assert len(mpc.parameter_names()) == qp.n_params
    rng = np.random.default_rng(2)
    t1, t2 = rng.normal(size=(2, qp.n_params))
    q1, h1, _ = qp.linear_terms(t1)
    q2, h2, _ = qp.linear_terms(t2)
    q3, h3, _ = qp.linear_terms(0.3 * t1 + 0.7 * t2)
    np.testing.assert_allclose(q3, 0.3 * q1 + 0.7 * q2, atol=1e-12)
    np.testing.assert_allclose(h3, 0.3 * h1 + 0.7 * h2, atol=1e-12)


def test_unconstrained_optimum_is_lqr_like() -> None:
    """Without constraints and with the LQR terminal cost, u_0 = -K x0."""
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    Q, R = np.eye(2), np.array([[0.5]])
    P, K = lqr(A, B, Q, R)
    np.testing.assert_allclose(P, Q + A.T @ P @ A - A.T @ P @ B @ K, atol=1e-9)
    mpc = LinearMPC(A, B, Q, R, horizon=3, P=P)
    x0 = np.array([1.0, -0.5])
    qp = mpc.condensed().instantiate(mpc.theta(x0))
    z = np.linalg.solve(qp.P, -qp.q)
    np.testing.assert_allclose(z[:1], -K @ x0, atol=1e-9)


def test_bad_inputs_raise() -> None:
    A, B = np.eye(2), np.ones((2, 1))
    with pytest.raises(InvalidProblemError, match="horizon"):
        LinearMPC(A, B, np.eye(2), np.eye(1), horizon=0)
    with pytest.raises(InvalidProblemError, match="B has shape"):
        LinearMPC(A, np.ones((3, 1)), np.eye(2), np.eye(1), horizon=2)
    with pytest.raises(InvalidProblemError, match="NaN"):
        LinearMPC(A, B, np.eye(2), np.eye(1), horizon=2, state_upper=np.array([np.nan, 1.0]))
    with pytest.raises(InvalidProblemError, match="lower"):
        LinearMPC(A, B, np.eye(2), np.eye(1), 2, input_lower=np.ones(1), input_upper=np.zeros(1))
    with pytest.raises(InvalidProblemError, match="without e"):
        LinearMPC(A, B, np.eye(2), np.eye(1), horizon=2, C=np.ones((1, 2)))
    mpc = LinearMPC(A, B, np.eye(2), np.eye(1), horizon=2)
    with pytest.raises(InvalidParameterError, match="reference"):
        mpc.theta(np.zeros(2), np.zeros((3, 2)))
