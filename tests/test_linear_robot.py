"""LinearRobot: a user's own linear MPC as a tmpc robot."""

from __future__ import annotations

import numpy as np
import pytest

from tmpc.errors import ConfigError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.robots.linear import LinearRobot
from tmpc.solvers import solve

DT = 0.1


def double_integrator(**targets: object) -> LinearRobot:
    mpc = LinearMPC(
        A=np.array([[1.0, DT], [0.0, 1.0]]),
        B=np.array([[DT**2 / 2], [DT]]),
        Q=np.diag([10.0, 1.0]),
        R=np.eye(1),
        horizon=15,
        input_lower=[-1.0],
        input_upper=[1.0],
    )
    return LinearRobot("di", mpc, DT, [-3.0, -1.0], [3.0, 1.0], **targets)  # type: ignore[arg-type]


def test_regulator_parameter_is_the_state_and_the_loop_converges() -> None:
    robot = double_integrator()
    assert robot.n_params == 2
    assert robot.sample(4, seed=0).shape == (4, 2)

    def controller(theta: np.ndarray) -> np.ndarray:
        solution = solve(robot.qp.instantiate(theta), "daqp")
        assert solution.x is not None
        return solution.x

    loop = robot.simulate(np.array([2.5, 0.0]), controller, steps=80)
    assert np.abs(loop.inputs).max() == pytest.approx(1.0)  # saturates early on
    assert np.linalg.norm(loop.states[-1]) < 1e-2


def test_target_tracking_reaches_the_target() -> None:
    robot = double_integrator(target_low=[-1.0, 0.0], target_high=[1.0, 0.0])
    assert robot.n_params == 4 and robot.layout.groups["reference"] == slice(2, 4)
    target = np.array([0.5, 0.0])

    def controller(theta: np.ndarray) -> np.ndarray:
        solution = solve(robot.qp.instantiate(theta), "daqp")
        assert solution.x is not None
        return solution.x

    loop = robot.simulate(np.array([-2.0, 0.0]), controller, steps=100, reference=target)
    assert np.abs(loop.states[-1] - target).max() < 1e-2


def test_bad_boxes_are_rejected() -> None:
    with pytest.raises(ConfigError, match="entries"):
        double_integrator(target_low=[0.0], target_high=[1.0])
    with pytest.raises(ConfigError, match="both"):
        double_integrator(target_low=[0.0, 0.0])
