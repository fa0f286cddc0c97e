r"""A tiny robot for the dataset-generator tests: a double integrator under MPC.

It implements every abstract method of :class:`tmpc.robots.base.Robot`, lives
at module level so that worker processes and Dask workers can import it
(``RobotSpec("toy_robot:load")``), and is small enough to solve thousands of
instances in a second.

Model (sampling period :math:`\Delta t`, state :math:`x = (p, v)`, input the
acceleration :math:`u`, zero-order hold):

.. math::

    x_{k+1} = \begin{bmatrix}1 & \Delta t\\ 0 & 1\end{bmatrix} x_k
              + \begin{bmatrix}\Delta t^2/2\\ \Delta t\end{bmatrix} u_k .

Condensed MPC over ``horizon`` steps, decision ``z = (u_0, ..., u_{N-1})``,
parameter ``θ = (p_0, v_0, p_ref)``:

.. math::

    \min_z \sum_{k=1}^{N} w_p (p_k - p_{ref})^2 + w_v v_k^2 + \sum_{k=0}^{N-1} w_u u_k^2
    \quad\text{s.t.}\quad |u_k| \le u_{max},\; |v_k| \le v_{max}\ (k = 1..N),

written as ``½ zᵀPz + qᵀz`` with ``P = 2(Γᵀ W Γ + w_u I)``. θ = 0 is the
equilibrium: z* = 0, no active row.

The module also registers ``toy_zero``, a solver adapter that always answers
``x = 0`` and claims optimality: certification rejects it unless z* = 0, which
is how the tests exercise the fallback solvers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tmpc.config import apply_overrides
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.program import QP
from tmpc.qp.rows import RowMetadata
from tmpc.qp.solution import STATUS_OPTIMAL, WarmStart
from tmpc.robots.base import ParameterLayout, Robot
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register


@dataclass(frozen=True)
class ToyConfig:
    """Config of the toy double integrator.

    Attributes
    ----------
    horizon: number of MPC steps N.
    sampling_period: Δt in seconds.
    max_accel: input limit u_max in m/s².
    max_velocity: state limit v_max in m/s.
    position_weight, velocity_weight, input_weight: w_p (1/m²), w_v (s²/m²), w_u (s⁴/m²).
    position_range: initial positions and references are uniform in ±this (m).
    velocity_range: initial velocities are uniform in ±this (m/s).
    """

    horizon: int = 5
    sampling_period: float = 0.1
    max_accel: float = 1.0
    max_velocity: float = 1.0
    position_weight: float = 10.0
    velocity_weight: float = 1.0
    input_weight: float = 0.1
    position_range: float = 1.0
    velocity_range: float = 1.0


class ToyRobot(Robot):
    """The double integrator of the module docstring."""

    def __init__(self, config: ToyConfig) -> None:
        self.name = "toy"
        self.config = config
        dt, N = config.sampling_period, config.horizon
        self.A = np.array([[1.0, dt], [0.0, 1.0]])
        self.B = np.array([[0.5 * dt * dt], [dt]])
        self.qp = self._build_qp()
        self.layout = ParameterLayout(
            names=("x0[0]", "x0[1]", "p_ref"),
            groups={"initial_state": slice(0, 2), "reference": slice(2, 3)},
            tokens=(("position", (0,)), ("velocity", (1,)), ("reference", (2,))),
        )
        assert self.qp.n == N

    def _build_qp(self) -> ParametricQP:
        c, N = self.config, self.config.horizon
        Phi = np.vstack([np.linalg.matrix_power(self.A, k) for k in range(1, N + 1)])  # (2N, 2)
        Gamma = np.zeros((2 * N, N))
        for k in range(1, N + 1):
            for j in range(k):
                Gamma[2 * k - 2 : 2 * k, j] = (np.linalg.matrix_power(self.A, k - 1 - j) @ self.B)[
                    :, 0
                ]
        W = np.diag(np.tile([c.position_weight, c.velocity_weight], N))
        P = 2.0 * (Gamma.T @ W @ Gamma + c.input_weight * np.eye(N))
        # predicted states X = Φ x0 + Γ z; tracking error E = X - S p_ref
        S = np.tile([1.0, 0.0], N)[:, None]
        theta_map = np.hstack([Phi, -S])  # E = Γ z + theta_map θ
        q_theta = 2.0 * Gamma.T @ W @ theta_map
        V = Gamma[1::2]  # velocity rows
        V_theta = Phi[1::2]
        eye = np.eye(N)
        G = np.vstack([eye, -eye, V, -V])
        h0 = np.concatenate([np.full(2 * N, c.max_accel), np.full(2 * N, c.max_velocity)])
        zeros = np.zeros((N, 1))
        h_theta = np.vstack(
            [np.zeros((2 * N, 3)), -np.hstack([V_theta, zeros]), np.hstack([V_theta, zeros])]
        )
        stage = np.concatenate(
            [np.arange(N), np.arange(N), np.arange(1, N + 1), np.arange(1, N + 1)]
        )
        quantity = ("u",) * (2 * N) + ("v",) * (2 * N)
        side = np.concatenate([np.ones(N), -np.ones(N), np.ones(N), -np.ones(N)]).astype(int)
        index = np.arange(N)
        pair = np.concatenate([index + N, index, index + 3 * N, index + 2 * N])
        rows = RowMetadata(stage, quantity, side, pair)
        return ParametricQP(P, G, np.zeros(N), q_theta, h0, h_theta, rows=rows, name="toy")

    @property
    def sampling_period(self) -> float:
        """Seconds between MPC steps."""
        return self.config.sampling_period

    def sample(self, n: int, seed: int) -> np.ndarray:
        """θ uniform in ±position_range × ±velocity_range × ±position_range."""
        c = self.config
        scale = np.array([c.position_range, c.velocity_range, c.position_range])
        return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 3)) * scale

    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> np.ndarray:
        """θ = (state, reference position; 0 when omitted)."""
        ref = np.zeros(1) if reference is None else np.atleast_1d(np.asarray(reference, float))
        return np.concatenate([np.asarray(state, dtype=float), ref])

    def first_input(self, z: ArrayLike, theta: ArrayLike) -> np.ndarray:
        """u_0 = z[0]."""
        return np.asarray(z, dtype=float)[:1]

    def step(self, state: ArrayLike, u: ArrayLike) -> np.ndarray:
        """Exact discrete double integrator."""
        return self.A @ np.asarray(state, dtype=float) + self.B @ np.asarray(u, dtype=float)

    def initial_states(self, n: int, seed: int) -> np.ndarray:
        """States uniform in ±position_range × ±velocity_range."""
        return self.sample(n, seed)[:, :2]


def load(**overrides: Any) -> ToyRobot:
    """The toy robot with config ``overrides`` applied (unknown fields raise ConfigError)."""
    return ToyRobot(apply_overrides(ToyConfig(), overrides, where="toy"))


def not_a_robot(**overrides: Any) -> object:
    """A factory that returns something else (for the error test)."""
    return object()


@register
class ZeroAdapter(SolverAdapter, name="toy_zero", module="numpy"):
    """A wrong solver: always answers x = 0 with zero duals, claiming optimality."""

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        return RawAnswer(STATUS_OPTIMAL, x=np.zeros(qp.n), y=np.zeros(qp.m))
