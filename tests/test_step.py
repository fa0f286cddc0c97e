"""The lean certified step (tmpc.control.step): candidates in order, each answer exact."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tmpc.robots
from tmpc.control.step import Candidate, StepController
from tmpc.errors import (
    ConfigError,
    InfeasibleProblemError,
    InvalidParameterError,
    InvalidProblemError,
)
from tmpc.learn.predictor import Predictor
from tmpc.qp.kernels import compiled
from tmpc.solvers import solve

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")

EXACT = 1e-6


def optimum(robot: Any, theta: np.ndarray) -> np.ndarray | None:
    """quadprog's z* of the robot's QP at θ (``None`` when infeasible)."""
    qp = robot.qp.instantiate(theta)
    try:
        return np.asarray(quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)[0], dtype=float)
    except ValueError:
        return None


def distance(z: np.ndarray, z_star: np.ndarray) -> float:
    return float(np.max(np.abs(z - z_star)) / max(1.0, np.max(np.abs(z_star))))


class FixedPredictor(Predictor):
    """The same probabilities for every θ (all rows inactive by default)."""

    def __init__(self, robot: Any, value: float = 0.0) -> None:
        self.name, self.n_params, self.n_rows = "constant", robot.qp.n_params, robot.qp.m
        self.value = np.full(robot.qp.m, value)

    def predict(self, theta: Any) -> tuple[np.ndarray, None]:
        self.check_theta(theta)
        return self.value.copy(), None


def run_episodes(robot: Any, controller: StepController, episodes: int, steps: int) -> list:
    """Closed loops driven by the controller; per step (θ, StepResult)."""
    records = []
    for x0 in robot.initial_states(episodes, seed=8):
        controller.reset()
        state = x0
        for _ in range(steps):
            theta = robot.theta(state)
            u, status = controller.step(theta)
            result = controller.last_result()
            np.testing.assert_array_equal(u, result.z[: controller.nu])
            assert status is result.candidate
            records.append((theta, result))
            state = robot.step(state, robot.first_input(result.z, theta))
    return records


@pytest.mark.parametrize("robot_name", tmpc.robots.ROBOTS)
def test_closed_loop_steps_are_exact_and_use_the_previous_set(robot_name: str) -> None:
    robot = tmpc.robots.load(robot_name)
    controller = StepController(robot.qp, FixedPredictor(robot), robot=robot)
    records = run_episodes(robot, controller, episodes=2, steps=20)
    candidates = [result.candidate for _, result in records]
    assert candidates[0] is not Candidate.PREVIOUS and candidates[20] is not Candidate.PREVIOUS
    assert candidates.count(Candidate.PREVIOUS) >= 20  # the active set rarely changes
    for theta, result in records:
        assert result.certificate.exact
        assert distance(result.z, optimum(robot, theta)) <= EXACT
        assert 0 <= result.rounds <= controller.kernel.max_iterations
        assert (result.rounds == 0) == (result.candidate is not Candidate.ACTIVE_SET)
        assert result.candidate is not Candidate.FALLBACK  # no numerical trouble here
        assert np.all(result.y[~result.active] == 0.0)


@pytest.mark.parametrize("robot_name", tmpc.robots.ROBOTS)
def test_transformer_only_variant_never_uses_the_previous_set(robot_name: str) -> None:
    robot = tmpc.robots.load(robot_name)
    controller = StepController(robot.qp, FixedPredictor(robot), robot=robot, use_previous=False)
    thetas = [*robot.sample(15, seed=12), *(2.0 * robot.sample(5, seed=13))]
    seen = set()
    for theta in thetas:
        z_star = optimum(robot, theta)
        if z_star is None:
            continue
        result = controller.step_result(theta)
        seen.add(result.candidate)
        assert result.candidate is not Candidate.PREVIOUS
        assert result.certificate.exact and distance(result.z, z_star) <= EXACT
    # the hard steps are the active-set method's, not DAQP's
    assert Candidate.ACTIVE_SET in seen and Candidate.FALLBACK not in seen


def test_infeasible_theta_raises_and_forgets_the_previous_set() -> None:
    robot = tmpc.robots.load("crazyflie")
    controller = StepController(robot.qp, FixedPredictor(robot), robot=robot)
    theta = robot.sample(1, seed=3)[0]
    controller.step(theta)
    assert controller.kernel.has_previous
    bad = next(s * theta for s in (10.0, 30.0, 100.0, 300.0) if optimum(robot, s * theta) is None)
    with pytest.raises(InfeasibleProblemError):
        controller.step(bad)
    assert not controller.kernel.has_previous
    with pytest.raises(ConfigError, match="no step"):
        controller.last_result()
    _, status = controller.step(theta)  # the next feasible step answers again
    assert controller.last_result().certificate.exact and status is not Candidate.PREVIOUS


def test_bad_input_raises_tmpc_errors() -> None:
    robot = tmpc.robots.load("upkie")
    controller = StepController(robot.qp, FixedPredictor(robot), robot=robot)
    for theta in (np.zeros(robot.qp.n_params + 1), np.full(robot.qp.n_params, np.nan), "x"):
        with pytest.raises(InvalidParameterError):
            controller.step(theta)
    with pytest.raises(ConfigError):
        StepController(robot.qp, FixedPredictor(tmpc.robots.load("atlas")))
    with pytest.raises(ConfigError, match="nu"):
        StepController(robot.qp, nu=0)
    with pytest.raises(ConfigError, match="threshold"):
        StepController(robot.qp, threshold=float("nan"))
    with pytest.raises(ConfigError, match="unknown option"):
        StepController.load("models/nowhere", solver="osqp")
    with pytest.raises(InvalidProblemError, match="max_rounds"):
        StepController(robot.qp, max_rounds=-1)


def test_a_saturated_vertex_is_answered_exactly_by_the_kernel_or_by_daqp() -> None:
    # A fallen Upkie: every ground-acceleration row is active (|W| = n = 50) with multipliers
    # ~1e3, so S_WW is ill-conditioned: the active-set method's answer needs iterative
    # refinement to certify. With the method capped at one iteration, DAQP (warm-started
    # from the best candidate's set) answers, made exact on its active set.
    robot = tmpc.robots.load("upkie")
    theta = np.array([7.73971574, 9.62070664, 16.58533647, 9.46553222, -0.75143345])
    reference = solve(robot.qp.instantiate(theta), "daqp")
    following = theta + np.array([0.3, 0.2, 0.2, 0.2, 0.0])  # the fall goes on
    for cap, expected in ((None, Candidate.ACTIVE_SET), (1, Candidate.FALLBACK)):
        controller = StepController(robot.qp, robot=robot)
        if cap is not None:
            controller.kernel.max_iterations = cap
        u, candidate = controller.step(theta)
        result = controller.last_result()
        assert candidate is expected and result.certificate.exact
        np.testing.assert_allclose(result.z, reference.x, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(u, result.z[: robot.nu])
        controller.step(following)
        np.testing.assert_allclose(
            controller.last_result().z,
            solve(robot.qp.instantiate(following), "daqp").x,
            atol=1e-9,
        )


def test_returned_inputs_are_copies_of_the_first_stage() -> None:
    robot = tmpc.robots.load("crazyflie")
    controller = StepController(robot.qp, robot=robot)  # previous set, then DAQP
    first, second = robot.sample(2, seed=21)
    u1, _ = controller.step(first)
    kept = u1.copy()
    controller.step(second)
    np.testing.assert_array_equal(u1, kept)
    assert u1.shape == (robot.nu,)
    np.testing.assert_allclose(u1, solve(robot.qp.instantiate(first), "daqp").x[:4], atol=1e-9)


@pytest.fixture(scope="module")
def upkie_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny transformer trained for two epochs on 200 Upkie instances."""
    pytest.importorskip("torch")
    from tmpc.datasets.generate import generate
    from tmpc.datasets.spec import GenerationConfig, RobotSpec
    from tmpc.datasets.store import load_dataset
    from tmpc.learn.training.fitting import TrainConfig
    from tmpc.learn.training.settings import ModelsConfig
    from tmpc.learn.training.suite import train_model
    from tmpc.learn.training.training_data import TrainingData
    from tmpc.learn.transformer import TransformerConfig

    folder = tmp_path_factory.mktemp("step_model")
    config = GenerationConfig(n=200, chunk_size=100, fallback_solvers=())
    generate(RobotSpec("upkie"), folder / "data", config, quiet=True)
    data = TrainingData.build(load_dataset(folder / "data"))
    small = TransformerConfig(d_model=16, n_heads=2, n_layers=1, d_feedforward=32, dropout=0.0)
    fast = TrainConfig(epochs=2, batch_size=64, patience=2)
    models = ModelsConfig(classifier=replace(small, linear_skip=True), classifier_training=fast)
    train_model(
        "transformer", data, models, out=folder / "transformer", device="cpu", progress=False
    )
    return folder


@pytest.mark.skipif(compiled() is None, reason="tmpc.qp._kernels not built")
def test_compiled_forward_step_equals_the_python_paths(upkie_model: Path) -> None:
    from tmpc.learn.deploy import compiled_available

    fast = StepController.load(upkie_model)  # the folder holding `transformer`
    python = StepController(fast.qp, fast.predictor, robot=fast.robot)
    numpy = StepController.load(upkie_model / "transformer", backend="numpy")
    assert fast.compiled_forward == compiled_available() and not python.compiled_forward
    robot = fast.robot
    thetas = [*robot.sample(20, seed=31), *(1.5 * robot.sample(10, seed=32))]
    for use_previous in (True, False):
        for controller in (fast, python, numpy):
            controller.use_previous = use_previous
            controller.reset()
        for theta in thetas:
            results = [c.step_result(theta) for c in (fast, python, numpy)]
            assert len({r.candidate for r in results}) == 1, [r.candidate for r in results]
            for result in results:
                assert result.certificate.exact
                assert distance(result.z, results[0].z) <= 1e-12
            assert distance(results[0].z, optimum(robot, theta)) <= EXACT
