r"""Your own linear MPC as a tmpc robot: :class:`LinearRobot`.

Wrap a :class:`~tmpc.mpc.linear_mpc.LinearMPC` and a box of initial states, and the rest
of tmpc works on it unchanged: ``tmpc data --robot my_module:factory``,
``tmpc train``, :class:`tmpc.TransformerMPC`. The parameter is

.. math::

    θ = (x_0, x_\text{target}) \quad\text{(reference held constant over the horizon)}

or just :math:`θ = x_0` with ``target=False`` (regulation to the origin). The
simulator is the MPC's own linear model, :math:`x_{k+1} = A x_k + B u_k`.
Samples are uniform in the boxes ``[initial_state_low, initial_state_high]``
and ``[target_low, target_high]``.

>>> import numpy as np
>>> from tmpc.mpc.linear_mpc import LinearMPC
>>> from tmpc.robots.linear import LinearRobot
>>> dt = 0.1
>>> mpc = LinearMPC(np.array([[1, dt], [0, 1]]), np.array([[dt**2 / 2], [dt]]),
...                 Q=np.diag([10.0, 1.0]), R=np.eye(1), horizon=20,
...                 input_lower=[-1.0], input_upper=[1.0])
>>> robot = LinearRobot("double_integrator", mpc, sampling_period=dt,
...                     initial_state_low=[-4, -1], initial_state_high=[4, 1])
>>> robot.sample(3, seed=0).shape
(3, 2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.robots.base import ParameterLayout, Robot, Signal, sampler_rng

__all__ = ["LinearRobot", "LinearRobotConfig"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LinearRobotConfig:
    """What defines a :class:`LinearRobot` besides its MPC.

    Attributes
    ----------
    sampling_period:
        Seconds between MPC steps.
    initial_state_low, initial_state_high:
        Box of sampled initial states (state units).
    target_low, target_high:
        Box of sampled target states, or ``None`` for ``θ = x0`` (target 0).
    """

    sampling_period: float
    initial_state_low: tuple[float, ...]
    initial_state_high: tuple[float, ...]
    target_low: tuple[float, ...] | None = None
    target_high: tuple[float, ...] | None = None


class LinearRobot(Robot):
    """A :class:`~tmpc.mpc.linear_mpc.LinearMPC` with a sampler and its own linear simulator.

    Parameters
    ----------
    name:
        Name used in messages, datasets and checkpoints.
    mpc:
        The MPC problem (condensed into the QP).
    sampling_period:
        Seconds between steps.
    initial_state_low, initial_state_high:
        Box of sampled initial states.
    target_low, target_high:
        Box of sampled targets; omit both for regulation to the origin (θ = x0).
    """

    def __init__(
        self,
        name: str,
        mpc: LinearMPC,
        sampling_period: float,
        initial_state_low: ArrayLike,
        initial_state_high: ArrayLike,
        target_low: ArrayLike | None = None,
        target_high: ArrayLike | None = None,
    ) -> None:
        nx, N = mpc.nx, mpc.horizon
        low, high = _box(initial_state_low, initial_state_high, nx, "initial_state")
        with_target = target_low is not None or target_high is not None
        target = _box(target_low, target_high, nx, "target") if with_target else None
        if not sampling_period > 0:
            raise ConfigError(f"sampling_period must be > 0 s, got {sampling_period}")
        self.name = name
        self.mpc = mpc
        self.config = LinearRobotConfig(
            float(sampling_period), tuple(low), tuple(high),
            None if target is None else tuple(target[0]),
            None if target is None else tuple(target[1]),
        )  # fmt: skip
        self._low, self._high, self._target = low, high, target
        # θ_mpc = (x0, r_1..r_N) = M θ with θ = (x0, target) or x0.
        d = 2 * nx if target is not None else nx
        M = np.zeros((nx + N * nx, d))
        M[:nx, :nx] = np.eye(nx)
        if target is not None:
            M[nx:, nx:] = np.tile(np.eye(nx), (N, 1))
        self.qp = mpc.condensed().compose(M)
        names = [f"x0[{i}]" for i in range(nx)]
        groups = {"initial_state": slice(0, nx)}
        if target is not None:
            names += [f"target[{i}]" for i in range(nx)]
            groups["reference"] = slice(nx, 2 * nx)
        self.layout = ParameterLayout(
            tuple(names), groups, tuple((names[i], (i,)) for i in range(d))
        )

    @property
    def sampling_period(self) -> float:
        return self.config.sampling_period

    def initial_states(self, n: int, seed: int) -> FloatArray:
        return sampler_rng(n, seed).uniform(self._low, self._high, (n, self.mpc.nx))

    def sample(self, n: int, seed: int) -> FloatArray:
        rng = sampler_rng(n, seed)
        x0 = rng.uniform(self._low, self._high, (n, self.mpc.nx))
        if self._target is None:
            return x0
        return np.hstack([x0, rng.uniform(*self._target, (n, self.mpc.nx))])

    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        state = np.asarray(state, dtype=float)
        if self._target is None:
            return state.copy()
        target = np.zeros(self.mpc.nx) if reference is None else np.asarray(reference, float)
        return np.concatenate([state, target])

    @property
    def nu(self) -> int:
        """Inputs per stage (the MPC's)."""
        return self.mpc.nu

    def input_signals(self) -> tuple[Signal, ...]:
        """The MPC's inputs, with its input box (infinite where it has none)."""
        mpc, inf = self.mpc, np.full(self.mpc.nu, np.inf)
        lower = -inf if mpc.input_lower is None else mpc.input_lower
        upper = inf if mpc.input_upper is None else mpc.input_upper
        names = mpc.input_names or tuple(f"u[{i}]" for i in range(mpc.nu))
        return tuple(
            Signal(name, "-", float(lo), float(hi))
            for name, lo, hi in zip(names, lower, upper, strict=True)
        )

    def first_input(self, z: ArrayLike, theta: ArrayLike) -> FloatArray:
        """``u_0 = z[:nu]``: the MPC's inputs are absolute."""
        return np.asarray(z, dtype=float)[: self.mpc.nu].copy()

    def step(self, state: ArrayLike, u: ArrayLike) -> FloatArray:
        """``A x + B u``; ``u`` is checked against the input box (:meth:`check_input`)."""
        x = np.asarray(state, dtype=float)
        if x.shape != (self.mpc.nx,):
            raise InvalidParameterError(
                f"{self.name}: the state has shape {x.shape}, expected ({self.mpc.nx},)"
            )
        return np.asarray(self.mpc.A @ x + self.mpc.B @ self.check_input(u))


def _box(low: ArrayLike | None, high: ArrayLike | None, size: int, name: str) -> tuple[
    FloatArray, FloatArray
]:  # fmt: skip
    if low is None or high is None:
        raise ConfigError(f"give both {name}_low and {name}_high")
    low_array, high_array = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if low_array.shape != (size,) or high_array.shape != (size,):
        raise ConfigError(f"{name}_low and {name}_high must have {size} entries (one per state)")
    if not np.all(np.isfinite(low_array) & np.isfinite(high_array) & (low_array <= high_array)):
        raise ConfigError(f"{name}_low must be finite and <= {name}_high")
    return low_array, high_array
