"""What a control loop calls on a tmpc controller: state in, absolute command out.

:class:`StepController` and :class:`TransformerMPC` share these calls, in the shape
that users of DAQP, acados and do-mpc know:

* ``controller.command(θ)`` — the **absolute** input to apply, in the robot's units
  (``robot.first_input(z*, θ)``: motor commands for the Crazyflie, joint torques
  for Atlas). The QP's own first-stage inputs ``z*[:nu]`` are a *deviation* for
  robots whose QP is in deviation coordinates (the Crazyflie's from hover thrust,
  Atlas' from ``u_ref - K δx``): they are never what the plant takes.
* ``controller(θ)`` — the optimal decision vector ``z*`` of the robot's QP, so that
  ``robot.simulate(x0, controller, steps)`` takes the controller directly (it
  applies ``first_input`` itself and calls :meth:`reset` first).
* ``controller.reset()`` — a new episode: state carried between calls (the
  previous working set) is forgotten.

A loop written by hand::

    controller.reset()
    for _ in range(steps):
        theta = robot.theta(state, reference)
        state = robot.step(state, controller.command(theta))
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError

__all__ = ["PlantCommands"]

FloatArray = NDArray[np.float64]


class PlantCommands:
    """The closed-loop calls (module docstring) on top of a controller's ``_solved``.

    Subclasses set :attr:`robot` (``None`` when built on a bare QP) and implement
    :meth:`_solved` and :meth:`reset`.
    """

    #: The robot whose QP is solved (``None``: a bare ``ParametricQP``, no plant).
    robot: Any

    def _solved(self, theta: ArrayLike) -> FloatArray:
        """The certified ``z*`` at θ (it may be an internal buffer: not kept)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Start a new episode."""
        raise NotImplementedError

    def __call__(self, theta: ArrayLike) -> FloatArray:
        """``z*``, the exact optimum of the robot's QP at θ (a copy): the controller
        protocol of :meth:`tmpc.robots.base.Robot.simulate`."""
        return np.array(self._solved(theta), dtype=float)

    def command(self, theta: ArrayLike) -> FloatArray:
        """The absolute input to apply at θ, in the robot's units:
        ``robot.first_input(z*, θ)`` (e.g. motor commands in [0, 1], torques in N m)."""
        robot = self.robot
        if robot is None:
            raise ConfigError(
                f"{type(self).__name__}.command needs the robot to map the QP's answer to "
                "the plant's input: build the controller with robot=... (load() does), or use "
                "step()/solve() for the QP's own first-stage inputs"
            )
        return np.asarray(robot.first_input(self._solved(theta), theta), dtype=float)
