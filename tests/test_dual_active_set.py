"""The dual active-set method of the range-space kernel (tmpc.qp.dual_active_set).

Against quadprog (an independent Goldfarb–Idnani solver) on θ inside the robots' boxes,
pushed out of them and near the feasibility boundary, from random and adversarial
starting sets (empty, every row, the true set with rows flipped, its complement); on
degenerate vertices (weakly active and duplicated rows); and on infeasible θ, which end
with a Farkas ray that proves them infeasible. Both backends, compiled and NumPy.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

import tmpc.robots
from tmpc.qp.dual_active_set import farkas_evidence
from tmpc.qp.kernels import compiled
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.range_space import Candidate, Failure, RangeSpaceData, RangeSpaceKernel

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")

BACKENDS = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(
    compiled() is None, reason="extension tmpc.qp._kernels not built"))]  # fmt: skip
EXACT = 1e-6
STARTS = ("empty", "full", "random", "flipped", "complement", "true")


def optimum(qp: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """quadprog's ``(z*, active rows)``, or ``None`` when the QP is infeasible."""
    try:
        z, _, _, _, y, _ = quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)
    except ValueError:
        return None
    return np.asarray(z, dtype=float), np.asarray(y) > 0


def distance(z: np.ndarray, z_star: np.ndarray) -> float:
    return float(np.max(np.abs(z - z_star)) / max(1.0, np.max(np.abs(z_star))))


def start_set(kind: str, active: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    m = active.size
    if kind == "empty":
        return np.zeros(m, dtype=bool)
    if kind == "full":
        return np.ones(m, dtype=bool)
    if kind == "random":
        return rng.random(m) < 0.2
    if kind == "flipped":  # the true set with a few rows flipped either way
        flipped = active.copy()
        flipped[rng.choice(m, size=min(m, 6), replace=False)] ^= True
        return flipped
    if kind == "complement":
        return ~active
    return active.copy()


@cache
def cases(robot_name: str) -> tuple[Any, list[np.ndarray], list[Any]]:
    """The robot, test θ (inside, pushed out 1.5–3×, scaled toward infeasibility) and
    quadprog's answers (``None``: infeasible)."""
    robot = tmpc.robots.load(robot_name)
    rng = np.random.default_rng(7)
    thetas = [
        *robot.sample(8, seed=41),
        *(t * rng.uniform(1.5, 3.0) for t in robot.sample(8, seed=42)),
        *(t * s for t, s in zip(robot.sample(4, seed=43), (5.0, 10.0, 30.0, 100.0), strict=True)),
    ]
    return robot, thetas, [optimum(robot.qp.instantiate(t)) for t in thetas]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("robot_name", tmpc.robots.ROBOTS)
def test_every_start_ends_at_the_exact_optimum_or_proves_infeasibility(
    robot_name: str, backend: str
) -> None:
    robot, thetas, answers = cases(robot_name)
    kernel = RangeSpaceKernel(RangeSpaceData.of(robot.qp), backend=backend)
    rng = np.random.default_rng(3)
    solved = proven = 0
    for theta, answer in zip(thetas, answers, strict=True):
        qp = robot.qp.instantiate(theta)
        for kind in STARTS:
            active = answer[1] if answer is not None else np.zeros(qp.m, dtype=bool)
            code = kernel.solve_complete(theta, start_set(kind, active, rng))
            if answer is None:
                assert code in (Failure.INFEASIBLE, Failure.NUMERICAL), (kind, code)
                if code == Failure.INFEASIBLE:
                    assert farkas_evidence(qp.G, qp.h, np.array(kernel.ray), 1e6) is not None
                    proven += 1
                continue
            assert code >= 0, (kind, Failure(code).name)
            assert kernel.certificate().exact
            assert distance(np.array(kernel.z), answer[0]) <= EXACT, kind
            assert code <= kernel.max_iterations
            solved += 1
    assert solved >= 12 * len(STARTS)
    if any(answer is None for answer in answers):
        assert proven >= 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_true_set_takes_no_iteration_and_keeps_its_label(backend: str) -> None:
    robot, thetas, answers = cases("crazyflie")
    kernel = RangeSpaceKernel(RangeSpaceData.of(robot.qp), backend=backend)
    theta, (z_star, active) = next((t, a) for t, a in zip(thetas, answers, strict=True) if a)
    assert kernel.solve_complete(theta, active, Candidate.PREDICTED) == 0
    assert kernel.candidate is Candidate.PREDICTED
    assert kernel.solve_complete(theta, ~active, Candidate.PREDICTED) > 0
    assert kernel.candidate is Candidate.ACTIVE_SET
    assert distance(np.array(kernel.z), z_star) <= EXACT


def degenerate_qp() -> ParametricQP:
    """min ½|z - c(θ)|², c = (2, θ₀): rows z₀ <= 1, z₁ <= 0, z₀ + z₁ <= 1, z₀ <= 1 again.

    At θ₀ = 0 the vertex (1, 0) has three rows active through two variables (z₁ <= 0
    weakly: its multiplier is 0), one of them twice: a degenerate vertex with dependent
    active rows.
    """
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    return ParametricQP(
        P=np.eye(2), G=G, q0=np.array([-2.0, 0.0]), q_theta=np.array([[0.0], [-1.0]]),
        h0=np.array([1.0, 0.0, 1.0, 1.0]), h_theta=np.zeros((4, 1)), name="degenerate",
    )  # fmt: skip


@pytest.mark.parametrize("backend", BACKENDS)
def test_degenerate_vertices_with_dependent_rows(backend: str) -> None:
    family = degenerate_qp()
    kernel = RangeSpaceKernel(RangeSpaceData.of(family), backend=backend)
    for value in (0.0, -0.5, 0.5, 3.0):
        theta = np.array([value])
        z_star, _ = optimum(family.instantiate(theta))  # type: ignore[misc]
        for mask in range(16):
            start = np.array([(mask >> i) & 1 for i in range(4)], dtype=bool)
            assert kernel.solve_complete(theta, start) >= 0, (value, start)
            assert kernel.certificate().exact
            assert distance(np.array(kernel.z), z_star) <= 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_infeasible_box_gives_its_farkas_ray(backend: str) -> None:
    # z₀ <= -1 and -z₀ <= -1 - θ (z₀ >= 1 + θ): infeasible for θ > -2
    family = ParametricQP(
        P=np.eye(1), G=np.array([[1.0], [-1.0]]), q0=np.zeros(1), q_theta=np.zeros((1, 1)),
        h0=np.array([-1.0, -1.0]), h_theta=np.array([[0.0], [-1.0]]), name="empty_box",
    )  # fmt: skip
    kernel = RangeSpaceKernel(RangeSpaceData.of(family), backend=backend)
    for start in ([False, False], [True, False], [False, True], [True, True]):
        assert kernel.solve_complete(np.array([0.5]), np.array(start)) == Failure.INFEASIBLE
        ray = np.array(kernel.ray)
        np.testing.assert_allclose(ray / ray.max(), [1.0, 1.0], atol=1e-12)
        qp = family.instantiate(np.array([0.5]))
        assert farkas_evidence(qp.G, qp.h, ray, 1e9) is not None
    assert kernel.solve_complete(np.array([-3.0]), np.array([True, True])) >= 0  # feasible
    np.testing.assert_allclose(kernel.z, [-1.0], atol=1e-12)


def test_farkas_evidence_refuses_what_is_no_proof() -> None:
    G, h = np.array([[1.0], [-1.0]]), np.array([-1.0, 2.0])  # -2 <= z <= -1: feasible
    assert farkas_evidence(G, h, np.array([1.0, 1.0]), 1.0) is None  # hᵀr = 1 > 0
    assert farkas_evidence(G, h, np.array([1.0, 0.0]), 1.0) is None  # Gᵀr = 1: no proof
    assert farkas_evidence(G, h, np.array([np.nan, 1.0]), 1.0) is None
    assert farkas_evidence(G, h, np.zeros(2), 1.0) is None


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_iteration_cap_bounds_the_call(backend: str) -> None:
    robot, thetas, answers = cases("crazyflie")
    kernel = RangeSpaceKernel(RangeSpaceData.of(robot.qp), backend=backend)
    theta, (_, active) = next((t, a) for t, a in zip(thetas, answers, strict=True) if a)
    kernel.max_iterations = 1
    code = kernel.solve_complete(theta, ~active)
    assert code == Failure.ITERATION_CAP
    with pytest.raises(Exception, match="max_iterations"):
        kernel.max_iterations = 0
