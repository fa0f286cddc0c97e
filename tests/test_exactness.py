"""Answers returned as optimal are exact, on parameters the models never saw.

For each robot, 100+ θ: in the sampling box, pushed 1.5–3× outside it, and on
the way to the feasibility boundary (the largest feasible multiple of a
sampled θ, found by bisection). The reference is quadprog (Goldfarb–Idnani,
an exact dual active-set method, independent of the seven solvers; P is
positive definite for all three robots), checked against DAQP. Every answer
that :func:`tmpc.solvers.solve` returns as optimal, for each of the seven
solvers, and every answer of :class:`TransformerMPC` with predictions that are
wrong on purpose, must lie within 1e-6 of it (max-norm, relative to
max(1, |z*|)).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

import tmpc.robots
from tmpc.control.loop import TransformerMPC
from tmpc.errors import InfeasibleProblemError
from tmpc.learn.predictor import Predictor
from tmpc.qp.program import QP
from tmpc.solvers import SOLVERS, solve

ROBOTS = ("upkie", "crazyflie", "atlas")
#: The bar of "optimal means exact": max |z - z*| / max(1, |z*|).
EXACT = 1e-6
#: Each solver must return at least this share of the feasible instances as optimal
#: (so that exactness is not met by declining to answer). How often a backend declines is
#: the backend's own property: with the locked versions, ProxQP (inner iterations capped
#: at 20 by its adapter, which bounds an infeasible call) declines 12 of the 110 Crazyflie
#: instances, most of them pushed out of the box; the execution loop answers those through
#: the exact path (tests/test_pipeline.py).
MIN_ANSWERED = 0.8

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")


def reference(qp: QP) -> NDArray[np.float64] | None:
    """quadprog's optimum of ``qp`` (no equalities here), or ``None`` when infeasible."""
    try:
        # quadprog solves min ½xᵀGx - aᵀx s.t. Cᵀx >= b: our G z <= h is -G z >= -h
        return np.asarray(quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)[0], dtype=float)
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


def distance(z: ArrayLike, z_star: NDArray[np.float64]) -> float:
    return float(np.max(np.abs(np.asarray(z) - z_star)) / max(1.0, np.max(np.abs(z_star))))


def _feasible(robot: object, theta: NDArray[np.float64]) -> bool:
    return reference(robot.qp.instantiate(theta)) is not None  # type: ignore[attr-defined]


def _boundary(robot: object, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """The largest feasible multiple (up to 10×) of ``theta``, by bisection."""
    low, high = 1.0, 10.0
    if _feasible(robot, high * theta):
        return high * theta
    for _ in range(12):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if _feasible(robot, middle * theta) else (low, middle)
    return low * theta


@cache
def instances(robot_name: str) -> tuple[object, list[NDArray[np.float64]], list[NDArray]]:
    """The robot, its feasible test θ (in the box, pushed out, near the boundary) and z*."""
    robot = tmpc.robots.load(robot_name)
    rng = np.random.default_rng(2026)
    inside = list(robot.sample(40, seed=101))
    pushed = [theta * rng.uniform(1.5, 3.0) for theta in robot.sample(40, seed=202)]
    boundary = [_boundary(robot, theta) for theta in robot.sample(30, seed=303)]
    thetas, optima = [], []
    for theta in inside + pushed + boundary:
        z_star = reference(robot.qp.instantiate(theta))
        if z_star is not None:
            thetas.append(theta)
            optima.append(z_star)
    assert len(thetas) >= 100, f"only {len(thetas)} feasible test θ for {robot_name}"
    return robot, thetas, optima


def test_reference_agrees_with_daqp() -> None:
    for name in ROBOTS:
        robot, thetas, optima = instances(name)
        for theta, z_star in zip(thetas, optima, strict=True):
            daqp = solve(robot.qp.instantiate(theta), "daqp")  # type: ignore[attr-defined]
            assert distance(daqp.x, z_star) <= 1e-8


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_every_optimal_answer_is_exact(robot_name: str, solver: str) -> None:
    robot, thetas, optima = instances(robot_name)
    answered, worst = 0, 0.0
    for theta, z_star in zip(thetas, optima, strict=True):
        solution = solve(robot.qp.instantiate(theta), solver, check=False)  # type: ignore[attr-defined]
        if solution.optimal:
            answered += 1
            worst = max(worst, distance(solution.x, z_star))
    assert worst <= EXACT, f"{solver} on {robot_name}: an optimal answer {worst:.2e} off z*"
    assert answered >= MIN_ANSWERED * len(thetas), f"{solver} answered {answered}/{len(thetas)}"


class PerturbedOracle(Predictor):
    """The true active set of known θ with rows flipped at random: a model that errs."""

    def __init__(self, table: dict[bytes, NDArray[np.float64]], n_params: int, n_rows: int):
        self.name = "perturbed_oracle"
        self.n_params, self.n_rows, self.threshold = n_params, n_rows, 0.5
        self.table = table

    def predict(self, theta: ArrayLike) -> tuple[NDArray[np.float64], None]:
        return self.table[np.ascontiguousarray(self.check_theta(theta)).tobytes()], None


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_every_transformer_mpc_answer_is_exact(robot_name: str, solver: str) -> None:
    robot, thetas, optima = instances(robot_name)
    qp = robot.qp  # type: ignore[attr-defined]
    rng = np.random.default_rng(7)
    table = {}
    for theta, z_star in zip(thetas[::3], optima[::3], strict=True):
        active = qp.instantiate(theta).G @ z_star >= qp.instantiate(theta).h - 1e-9
        flips = rng.random(qp.m) < 0.02  # drop true rows and add false ones
        table[np.ascontiguousarray(theta).tobytes()] = (active ^ flips).astype(float)
    pipeline = TransformerMPC(qp, PerturbedOracle(table, qp.n_params, qp.m), solver)
    worst = 0.0
    for theta, z_star in zip(thetas[::3], optima[::3], strict=True):
        result = pipeline.solve(theta)
        worst = max(worst, distance(result.x, z_star))
    assert worst <= EXACT, f"TransformerMPC with {solver} on {robot_name}: {worst:.2e} off z*"


def test_infeasible_theta_through_the_loop_is_an_infeasibility_error() -> None:
    robot = tmpc.robots.load("crazyflie")
    theta = np.zeros(robot.qp.n_params)
    theta[0] = 50.0  # 50 m from the position box: no input sequence reaches it
    assert reference(robot.qp.instantiate(theta)) is None
    table = {np.ascontiguousarray(theta).tobytes(): np.zeros(robot.qp.m)}
    pipeline = TransformerMPC(robot.qp, PerturbedOracle(table, robot.qp.n_params, robot.qp.m))
    with pytest.raises(InfeasibleProblemError):
        pipeline.solve(theta)
