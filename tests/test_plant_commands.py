"""The controller as users write a loop: command(θ), controller(θ), reset, robot.step checks.

Per robot: ``robot.simulate`` takes ``StepController`` and ``TransformerMPC`` directly,
``command`` is the absolute input (``first_input`` of the optimum) and the closed loop
equals the exact MPC's (quadprog answering every step) within 1e-6.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import tmpc
import tmpc.robots
from tmpc.control.step import StepController
from tmpc.errors import ConfigError, InfeasibleProblemError, InvalidParameterError
from tmpc.learn.predictor import AllInactivePredictor
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.robots.linear import LinearRobot

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")

EXACT = 1e-6
STEPS = {"upkie": 40, "crazyflie": 40, "atlas": 15}


def exact_policy(robot: Any) -> Any:
    def policy(theta: np.ndarray) -> np.ndarray:
        qp = robot.qp.instantiate(theta)
        return np.asarray(quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)[0], dtype=float)

    return policy


def double_integrator() -> LinearRobot:
    dt = 0.1
    mpc = LinearMPC(
        A=np.array([[1.0, dt], [0.0, 1.0]]),
        B=np.array([[dt**2 / 2], [dt]]),
        Q=np.diag([10.0, 1.0]),
        R=np.eye(1),
        horizon=12,
        input_lower=[-1.0],
        input_upper=[1.0],
        state_lower=[-5.0, -2.0],
        state_upper=[5.0, 2.0],
    )
    return LinearRobot("double_integrator", mpc, dt, [-4.0, -1.5], [4.0, 1.5])


@pytest.fixture(scope="module")
def robots() -> dict[str, Any]:
    loaded: dict[str, Any] = {name: tmpc.robots.load(name) for name in tmpc.robots.ROBOTS}
    loaded["double_integrator"] = double_integrator()
    return loaded


def controllers(robot: Any) -> dict[str, Any]:
    predictor = AllInactivePredictor(robot.qp.n_params, robot.qp.m)
    return {
        "step": StepController(robot.qp, predictor, robot=robot),
        "transformer_mpc": tmpc.TransformerMPC(robot.qp, predictor, robot=robot),
    }


@pytest.mark.parametrize("name", [*tmpc.robots.ROBOTS, "double_integrator"])
def test_simulate_takes_both_controllers_and_equals_the_exact_loop(
    robots: dict[str, Any], name: str
) -> None:
    robot = robots[name]
    steps = STEPS.get(name, 40)
    x0 = robot.initial_states(1, seed=5)[0]
    exact = robot.simulate(x0, exact_policy(robot), steps)
    for label, controller in controllers(robot).items():
        loop = robot.simulate(x0, controller, steps)
        gap = np.max(np.abs(loop.states - exact.states))
        assert gap <= EXACT, f"{label}: state gap {gap:.2e}"
        assert np.max(np.abs(loop.inputs - exact.inputs)) <= EXACT, label
        assert controller.last_result().certificate.exact


@pytest.mark.parametrize("name", [*tmpc.robots.ROBOTS, "double_integrator"])
def test_command_is_the_absolute_input_and_step_its_qp_deviation(
    robots: dict[str, Any], name: str
) -> None:
    robot = robots[name]
    theta = robot.theta(robot.initial_states(1, seed=2)[0])
    z_star = exact_policy(robot)(theta)
    for controller in controllers(robot).values():
        command = controller.command(theta)
        np.testing.assert_allclose(command, robot.first_input(z_star, theta), atol=EXACT)
        np.testing.assert_allclose(controller(theta), z_star, atol=EXACT)
        robot.check_input(command)  # within the robot's limits
    u0, _ = controllers(robot)["step"].step(theta)
    np.testing.assert_allclose(u0, z_star[: robot.nu], atol=EXACT)
    if name == "crazyflie":  # the QP's inputs are deviations from hover thrust
        hover = robot.config.hover_command
        np.testing.assert_allclose(controllers(robot)["step"].command(theta), hover + u0)


def test_a_hand_written_loop_with_command_equals_simulate(robots: dict[str, Any]) -> None:
    robot = robots["crazyflie"]
    controller = StepController(robot.qp, robot=robot)
    x0, reference = robot.initial_states(1, seed=1)[0], np.array([0.5, 0.0, 0.5])
    loop = robot.simulate(x0, controller, 30, reference=reference)
    controller.reset()
    state = x0
    for _ in range(30):
        state = robot.step(state, controller.command(robot.theta(state, reference)))
    np.testing.assert_allclose(state, loop.states[-1], atol=1e-12)
    assert np.linalg.norm(loop.states[-1][:3] - reference) < np.linalg.norm(x0[:3] - reference)


def test_simulate_names_a_step_method_passed_as_the_controller(robots: dict[str, Any]) -> None:
    robot = robots["upkie"]
    controller = StepController(robot.qp, robot=robot)
    with pytest.raises(InvalidParameterError, match="not its step method"):
        robot.simulate(robot.initial_states(1, seed=0)[0], controller.step, 5)
    with pytest.raises(InvalidParameterError, match=r"shape \(3,\)"):
        robot.simulate(robot.initial_states(1, seed=0)[0], lambda theta: np.zeros(3), 5)


@pytest.mark.parametrize("name", [*tmpc.robots.ROBOTS, "double_integrator"])
def test_robot_step_refuses_inputs_outside_limits_or_of_the_wrong_size(
    robots: dict[str, Any], name: str
) -> None:
    robot = robots[name]
    state = robot.initial_states(1, seed=0)[0]
    upper = np.array([s.upper for s in robot.input_signals()])
    lower = np.array([s.lower for s in robot.input_signals()])
    inside = np.where(np.isfinite(lower), lower, 0.0)
    robot.step(state, inside)  # accepted
    robot.step(state, inside - 1e-9 * np.isfinite(lower))  # rounding on a bound: clipped
    beyond = upper.copy()
    beyond[0] = upper[0] + 0.1 * max(1.0, abs(upper[0]))
    with pytest.raises(InvalidParameterError, match="outside its limits"):
        robot.step(state, np.where(np.isfinite(beyond), beyond, 0.0))
    with pytest.raises(InvalidParameterError, match="shape"):
        robot.step(state, np.zeros(robot.nu + 1))
    with pytest.raises(InvalidParameterError, match="NaN"):
        robot.step(state, np.full(robot.nu, np.nan))


def test_the_qp_deviation_applied_as_a_motor_command_is_refused(robots: dict[str, Any]) -> None:
    """The loop users wrote by mistake: step()'s Δu as the motor command."""
    robot = robots["crazyflie"]
    controller = StepController(robot.qp, robot=robot)
    state = robot.initial_states(1, seed=0)[0]
    with pytest.raises(InvalidParameterError, match=r"controller\.command"):
        for _ in range(50):
            u0, _ = controller.step(robot.theta(state))
            state = robot.step(state, u0)


def test_theta_of_another_robot_names_the_qp(robots: dict[str, Any]) -> None:
    crazyflie, upkie = robots["crazyflie"], robots["upkie"]
    controller = StepController(crazyflie.qp, robot=crazyflie)
    with pytest.raises(InvalidParameterError, match=r"crazyflie.*another robot"):
        controller.step(upkie.sample(1, seed=0)[0])


def test_command_without_a_robot_says_what_to_pass(robots: dict[str, Any]) -> None:
    robot = robots["upkie"]
    controller = StepController(robot.qp)
    theta = robot.sample(1, seed=0)[0]
    with pytest.raises(ConfigError, match="robot="):
        controller.command(theta)
    np.testing.assert_allclose(controller(theta), exact_policy(robot)(theta), atol=EXACT)


def test_an_infeasible_step_points_at_the_command(robots: dict[str, Any]) -> None:
    robot = robots["double_integrator"]
    controller = StepController(robot.qp, robot=robot)
    with pytest.raises(InfeasibleProblemError, match=r"command\(θ\)"):
        controller.command(np.array([4.9, 2.0]))  # too fast to stop within the state box


def test_the_step_docstrings_say_what_the_readme_says() -> None:
    import tmpc.control.step as step_module

    for doc in (step_module.__doc__, StepController.step.__doc__):
        assert doc is not None and "candidate" in doc
        assert "u, status" not in doc
    assert "deviation" in (StepController.step.__doc__ or "")
