"""The range-space kernel of any working set (tmpc.qp.range_space): fixtures with known
optima, the compiled kernel against its NumPy reference, and exactness on the robots."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

import tmpc.robots
from tmpc.errors import InvalidParameterError, InvalidProblemError
from tmpc.qp.certificate import certify
from tmpc.qp.kernels import compiled
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.range_space import (
    Candidate,
    Failure,
    RangeSpaceData,
    RangeSpaceKernel,
    StepCode,
    shift_map,
)
from tmpc.qp.rows import RowMetadata
from tmpc.solvers import solve

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")

BACKENDS = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(
    compiled() is None, reason="extension tmpc.qp._kernels not built"))]  # fmt: skip
needs_compiled = pytest.mark.skipif(compiled() is None, reason="tmpc.qp._kernels not built")
#: The bar of "optimal means exact": max |z - z*| / max(1, |z*|).
EXACT = 1e-6


def box_qp(duplicate: bool = False) -> ParametricQP:
    """min ½|z|² - (1 + θ)ᵀz s.t. -1 <= z <= ½ (z ∈ R²): z* = clip(1 + θ, -1, ½).

    With ``duplicate``, the upper row of z₀ appears twice (a dependent pair).
    """
    G = np.vstack([np.eye(2), -np.eye(2)] + ([np.eye(2)[:1]] if duplicate else []))
    h0 = np.concatenate([[0.5, 0.5, 1.0, 1.0], [0.5] if duplicate else []])
    return ParametricQP(
        P=np.eye(2), G=G, q0=-np.ones(2), q_theta=-np.eye(2), h0=h0,
        h_theta=np.zeros((G.shape[0], 2)), name="box",
    )  # fmt: skip


def quadprog_optimum(qp: Any) -> np.ndarray | None:
    try:
        return np.asarray(quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)[0], dtype=float)
    except ValueError:  # infeasible
        return None


def distance(z: np.ndarray, z_star: np.ndarray) -> float:
    return float(np.max(np.abs(z - z_star)) / max(1.0, np.max(np.abs(z_star))))


@pytest.mark.parametrize("backend", BACKENDS)
def test_known_optimum_on_the_right_set(backend: str) -> None:
    kernel = RangeSpaceKernel(RangeSpaceData.of(box_qp()), backend=backend)
    theta = np.array([1.0, -0.5])  # z* = (½, ½): both upper rows active, duals ½ and 0 ... see y
    rounds = kernel.solve(theta, np.array([True, False, False, False]))
    # 1 + θ = (2, ½): z₀ clipped at ½ (dual 1.5), z₁ = ½ exactly at its bound (dual 0)
    assert rounds == 0
    np.testing.assert_allclose(kernel.z, [0.5, 0.5], atol=1e-14)
    np.testing.assert_allclose(kernel.y, [1.5, 0.0, 0.0, 0.0], atol=1e-14)
    assert kernel.candidate is Candidate.FALLBACK and kernel.rounds == 0
    assert kernel.certificate().exact


@pytest.mark.parametrize("backend", BACKENDS)
def test_repair_adds_violated_rows_and_drops_negative_multipliers(backend: str) -> None:
    kernel = RangeSpaceKernel(RangeSpaceData.of(box_qp()), backend=backend)
    theta = np.array([2.0, -3.0])  # 1 + θ = (3, -2): z* = (½, -1), rows 0 and 3 active
    assert kernel.solve(theta, np.zeros(4, dtype=bool)) == 1  # empty set: one round adds both
    np.testing.assert_allclose(kernel.z, [0.5, -1.0], atol=1e-14)
    np.testing.assert_allclose(kernel.y, [2.5, 0.0, 0.0, 1.0], atol=1e-14)
    np.testing.assert_array_equal(kernel.active, [True, False, False, True])
    # row 1 (z₁ = ½) gets a negative multiplier and leaves; then row 3 is violated and joins
    assert kernel.solve(theta, np.array([True, True, False, False])) == 2
    np.testing.assert_array_equal(kernel.active, [True, False, False, True])
    strict = RangeSpaceKernel(RangeSpaceData.of(box_qp()), max_rounds=0, backend=backend)
    assert strict.solve(theta, np.zeros(4, dtype=bool)) == Failure.UNCERTIFIED


@pytest.mark.parametrize("backend", BACKENDS)
def test_dependent_and_oversized_sets_are_rejected(backend: str) -> None:
    kernel = RangeSpaceKernel(RangeSpaceData.of(box_qp(duplicate=True)), backend=backend)
    theta = np.array([1.0, -1.0])  # z* = (½, 0): row 0 and its duplicate 4 active
    assert kernel.solve(theta, np.array([True, False, False, False, True])) == Failure.DEPENDENT
    assert kernel.solve(theta, np.array([True, True, True, False, False])) == Failure.TOO_MANY
    assert kernel.solve(theta, np.array([True, False, False, False, False])) == 0


def test_shift_map_moves_each_row_one_stage_and_keeps_the_last() -> None:
    # stages 0..2 of an input u (two sides each), a state x at stages 1..2, a stage-less row
    quantity = ("u", "u", "u", "u", "u", "u", "x", "x", "c")
    stage = [0, 0, 1, 1, 2, 2, 1, 2, -1]
    side = [1, -1, 1, -1, 1, -1, 0, 0, 0]
    rows = RowMetadata(np.array(stage), quantity, np.array(side), np.full(9, -1))
    np.testing.assert_array_equal(shift_map(rows), [2, 3, 4, 5, 4, 5, 7, 7, 8])


def test_previous_set_is_shifted_on_a_robot() -> None:
    """Along a closed loop, a step whose active set is the previous one shifted is answered
    by the PREVIOUS candidate in round 0, on exactly that shifted set."""
    robot = tmpc.robots.load("upkie")
    shift = shift_map(robot.qp.rows)
    kernel = RangeSpaceKernel(RangeSpaceData.of(robot.qp))

    def controller(theta: np.ndarray) -> np.ndarray:
        return solve(robot.qp.instantiate(theta), "daqp").x  # type: ignore[return-value]

    run = robot.simulate(robot.initial_states(1, seed=3)[0], controller, 30)
    sets = [solve(robot.qp.instantiate(t), "daqp").y > 0 for t in run.thetas]
    checked = 0
    for k in range(len(sets) - 1):
        if not np.array_equal(sets[k + 1], sets[k][shift]):
            continue
        kernel.reset()
        assert kernel.step(run.thetas[k + 1], True, 0.5, complete=False) == StepCode.NUMERICAL
        assert kernel.solve(run.thetas[k], sets[k]) == 0
        assert (
            kernel.step(run.thetas[k + 1], use_previous=True, threshold=0.5) == Candidate.PREVIOUS
        )
        assert kernel.rounds == 0 and kernel.candidate is Candidate.PREVIOUS
        np.testing.assert_array_equal(kernel.active, sets[k][shift])
        assert kernel.step(run.thetas[k + 1], False, 0.5, complete=False) == StepCode.NUMERICAL
        checked += 1
    assert checked >= 10


@cache
def robot_cases(name: str) -> tuple[object, list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The robot, θ (30 sampled, 10 pushed ×2 outside the box), their z* and active rows."""
    robot = tmpc.robots.load(name)
    thetas = [*robot.sample(30, seed=91), *(2.0 * robot.sample(10, seed=92))]
    kept, optima, active = [], [], []
    for theta in thetas:
        qp = robot.qp.instantiate(theta)
        z_star = quadprog_optimum(qp)
        if z_star is None:
            continue
        answer = solve(qp, "daqp")
        kept.append(theta)
        optima.append(z_star)
        active.append(answer.y > 0)
    return robot, kept, optima, active


def candidate_sets(active: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """The true set, the empty set, and the true set with two rows flipped."""
    flipped = active.copy()
    flipped[rng.choice(active.size, 2, replace=False)] ^= True
    return [active, np.zeros_like(active), flipped]


def agreement_scales(data: RangeSpaceData, theta: np.ndarray, kernel: RangeSpaceKernel) -> dict:
    """What 1e-12 is relative to, per output: the size of the terms each one sums.

    ``z = z_u - Σ λ_a M_a`` and ``s = h - Gz`` lose digits to cancellation when their
    terms are large (Upkie's pushed θ: |z_u| ~ 50, |z| = 10); ``λ`` solves ``S_WW λ = -s_u``
    and carries rounding times cond(S_WW), whatever the summation order.
    """
    rows = np.flatnonzero(kernel.active)
    z_u = data.z0 + data.z_theta @ theta
    terms = np.abs(kernel.y[rows, None] * data.gain[rows]).max(initial=0.0)
    size_z = max(1.0, np.abs(z_u).max(), terms)
    h = data.qp.h0 + data.qp.h_theta @ theta
    size_s = max(1.0, np.abs(h).max(), np.abs(data.qp.G).sum(axis=1).max() * size_z)
    condition = np.linalg.cond(data.S[np.ix_(rows, rows)]) if rows.size else 1.0
    size_y = max(1.0, np.abs(kernel.y).max()) * max(
        1.0, 100 * np.finfo(float).eps * condition / 1e-12
    )
    return {"z": size_z, "slack": size_s, "y": size_y}


@needs_compiled
@pytest.mark.parametrize("robot_name", tmpc.robots.ROBOTS)
def test_compiled_equals_numpy_reference(robot_name: str) -> None:
    robot, thetas, _, active = robot_cases(robot_name)
    data = RangeSpaceData.of(robot.qp)  # type: ignore[attr-defined]
    fast, slow = RangeSpaceKernel(data, backend="compiled"), RangeSpaceKernel(data, backend="numpy")
    rng = np.random.default_rng(5)
    accepted = 0
    for theta, rows in zip(thetas, active, strict=True):
        for working in candidate_sets(rows, rng):
            code = fast.solve(theta, working)
            assert code == slow.solve(theta, working)
            if code < 0:
                continue
            accepted += 1
            np.testing.assert_array_equal(fast.active, slow.active)
            for name, scale in agreement_scales(data, theta, slow).items():
                gap = np.max(np.abs(getattr(fast, name) - getattr(slow, name)))
                assert gap <= 1e-12 * scale, (name, gap, scale)
            assert fast.certificate().exact and slow.certificate().exact
    assert accepted >= len(thetas)


@pytest.mark.parametrize("robot_name", tmpc.robots.ROBOTS)
def test_accepted_answers_are_the_exact_optimum(robot_name: str) -> None:
    robot, thetas, optima, active = robot_cases(robot_name)
    kernel = RangeSpaceKernel(RangeSpaceData.of(robot.qp))  # type: ignore[attr-defined]
    rng = np.random.default_rng(6)
    accepted = 0
    for theta, z_star, rows in zip(thetas, optima, active, strict=True):
        for working in candidate_sets(rows, rng):
            if kernel.solve(theta, working) < 0:
                continue
            accepted += 1
            assert distance(kernel.z, z_star) <= EXACT
            qp = robot.qp.instantiate(theta)  # type: ignore[attr-defined]
            independent = certify(qp, kernel.z, kernel.y, "exact")
            assert independent.exact, independent.failures()
            mine = kernel.certificate()
            assert mine.exact
            assert mine.primal_residual == pytest.approx(independent.primal_residual, abs=1e-12)
            assert mine.dual_residual == pytest.approx(independent.dual_residual, abs=1e-9)
    assert accepted >= len(thetas)  # every true set at least


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_input_raises_tmpc_errors(backend: str) -> None:
    kernel = RangeSpaceKernel(RangeSpaceData.of(box_qp()), backend=backend)
    rows = np.zeros(4, dtype=bool)
    for theta in (np.zeros(3), np.zeros((1, 2)), [np.nan, 0.0], [np.inf, 0.0], ["a", "b"]):
        with pytest.raises(InvalidParameterError):
            kernel.solve(theta, rows)
    with pytest.raises(InvalidParameterError, match="working set"):
        kernel.solve(np.zeros(2), np.zeros(3, dtype=bool))
    with pytest.raises(InvalidParameterError):
        kernel.step(np.full(2, np.nan), use_previous=True, threshold=0.5)
    qp = box_qp()
    steep = ParametricQP(qp.P, qp.G, qp.q0, -3.0 * np.eye(2), qp.h0, qp.h_theta)
    with pytest.raises(InvalidParameterError, match="overflow"):  # finite θ, q(θ) = -1 - 3θ
        RangeSpaceKernel(RangeSpaceData.of(steep), backend=backend).solve(np.full(2, 1e308), rows)


def test_unsupported_problems_are_refused() -> None:
    qp = box_qp()
    with_equality = ParametricQP(
        qp.P, qp.G, qp.q0, qp.q_theta, qp.h0, qp.h_theta,
        A=np.ones((1, 2)), b0=np.zeros(1), b_theta=np.zeros((1, 2)),
    )  # fmt: skip
    with pytest.raises(InvalidProblemError, match="equality"):
        RangeSpaceData.of(with_equality)
    semidefinite = ParametricQP(np.diag([1.0, 0.0]), qp.G, qp.q0, qp.q_theta, qp.h0, qp.h_theta)
    with pytest.raises(InvalidProblemError, match="positive definite"):
        RangeSpaceData.of(semidefinite)
    with pytest.raises(InvalidProblemError, match="backend"):
        RangeSpaceKernel(RangeSpaceData.of(qp), backend="fortran")
