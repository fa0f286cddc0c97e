r"""The Crazyflie 2.x quadrotor stabilised to hover (TinyMPC's hover benchmark).

**Model.** 13-state rigid body :math:`s = (r, q, v, ω)`: position :math:`r`
(m, world), unit quaternion :math:`q` (scalar first, body → world), velocity
:math:`v` (m/s, world), body rates :math:`ω` (rad/s, body); input: the four
normalised motor commands :math:`u \in [0, 1]^4`:

.. math::

    \dot r = v,\quad \dot q = \tfrac12 q \otimes (0, ω),\quad
    \dot v = -g e_z + \tfrac1m R(q)\, (0, 0, k_t \textstyle\sum_i u_i),\quad
    \dot ω = J^{-1}(τ(u) - ω \times J ω),

with the mixer :math:`τ = (a k_t [-1,-1,1,1] u,\; a k_t [-1,1,1,-1] u,\;
k_m [-1,1,-1,1] u)`, arm :math:`a`, :math:`k_m = 0.0008\,k_t` (physical
parameters of ``crazyflie/PROVENANCE.md``, from TinyMPC).

**Linearisation** (as TinyMPC derives its published matrices): one RK4 step
of length :math:`1/f` with the input held (zero-order hold) is linearised at
hover (:math:`q = 1`, :math:`u_h = mg / (4 k_t)`), by complex-step
differentiation, and reduced to 12 states with the attitude Jacobian
:math:`E = \mathrm{diag}(I_3, G(q), I_6)`: :math:`A = E^\top A_{13} E`,
:math:`B = E^\top B_{13}`. The 12 states are :math:`x = (r, φ, v, ω)` with the
Rodrigues parameters :math:`φ = q_v / q_w`; the inputs are
:math:`Δu = u - u_h`. At 20, 50 and 100 Hz this reproduces TinyMPC's published
matrices (``tests/test_robots.py``).

**MPC** (:class:`~tmpc.mpc.linear_mpc.LinearMPC`, condensed): TinyMPC's hover weights
(``Q``, ``R``), horizon 10, terminal cost the LQR cost-to-go (TinyMPC's cached
``P∞``), input limits :math:`Δu \in [-u_h, 1 - u_h]` (motor commands in
[0, 1]) and the state box :math:`|x_i| \le 5`. θ = (x0, hover position):
the reference is the hover state at the target position at every stage.

**Simulation**: the nonlinear 13-state model, RK4 with
``simulation_substeps`` sub-steps per control period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.mpc.lqr import lqr
from tmpc.robots.base import ParameterLayout, Robot, Signal, sampler_rng
from tmpc.robots.rigid import (
    attitude_jacobian,
    complex_step_jacobian,
    quaternion_from_axis_angle,
    rk4,
    rodrigues_from_quaternion,
    rotation_matrix,
)

__all__ = ["Crazyflie", "CrazyflieConfig", "hover_linearisation"]

FloatArray = NDArray[np.float64]

#: Crazyflie 2.x inertia (kg m², row-major), from TinyMPC (crazyflie/PROVENANCE.md).
CRAZYFLIE_INERTIA = (1.66e-5, 0.83e-6, 0.72e-6, 0.83e-6, 1.66e-5, 1.8e-6, 0.72e-6, 1.8e-6, 2.93e-5)
#: TinyMPC's hover-example state weights (x, y, z, φ, v, ω).
TINYMPC_Q = (100.0, 100.0, 100.0, 4.0, 4.0, 400.0, 4.0, 4.0, 4.0, 2.0408163, 2.0408163, 4.0)
STATE_NAMES = ("x", "y", "z", "rx", "ry", "rz", "vx", "vy", "vz", "wx", "wy", "wz")
INPUT_NAMES = tuple(f"motor[{i}]" for i in range(4))
#: The 13 simulator states (position, quaternion scalar first, velocity, body rates), units.
SIMULATOR_STATES = (
    *((f"{a}", "m") for a in "xyz"),
    *((f"q{a}", "-") for a in "wxyz"),
    *((f"v{a}", "m/s") for a in "xyz"),
    *((f"w{a}", "rad/s") for a in "xyz"),
)


@dataclass(frozen=True)
class CrazyflieConfig:
    """Configuration of the Crazyflie hover MPC.

    Attributes
    ----------
    control_rate_hz:
        MPC rate (Hz); the sampling period is ``1 / control_rate_hz``. TinyMPC
        publishes 20, 50 and 100 Hz models; its hover example runs at 20 Hz.
    horizon:
        Number of MPC steps ``N``.
    state_cost, input_cost:
        Diagonals of ``Q`` (12 entries, in the units of ``x``) and ``R`` (4).
    terminal_cost:
        ``"lqr"``: the infinite-horizon LQR cost-to-go of ``(A, B, Q, R)``;
        ``"stage"``: ``Q``.
    state_bound:
        Box ``|x_i| <= state_bound`` on the 12 states at stages 1..N (m, -, m/s,
        rad/s; TinyMPC's example uses 5).
    mass:
        kg.
    arm_length:
        Distance from the centre to each motor axis projected on x and y (m).
    inertia:
        Inertia matrix, row-major (kg m²).
    thrust_coefficient:
        ``k_t``: thrust of one motor per unit command (N).
    torque_to_thrust:
        ``k_m / k_t`` (m).
    gravity:
        m/s².
    simulation_substeps:
        RK4 sub-steps per control period of the nonlinear simulator.
    target_position_range:
        Hover targets are drawn uniformly in ``[-a, a]³`` (m).
    position_offset_range:
        Initial position = target + uniform ``[-a, a]³`` (m).
    attitude_range:
        Initial attitude: uniform random axis, angle uniform in ``[0, a]`` (rad).
    velocity_range:
        Initial velocity uniform in ``[-a, a]³`` (m/s).
    rate_range:
        Initial body rates uniform in ``[-a, a]³`` (rad/s).
    """

    control_rate_hz: float = 20.0
    horizon: int = 10
    state_cost: tuple[float, ...] = TINYMPC_Q
    input_cost: tuple[float, ...] = (4.0, 4.0, 4.0, 4.0)
    terminal_cost: Literal["lqr", "stage"] = "lqr"
    state_bound: float = 5.0
    mass: float = 0.035
    arm_length: float = 0.046 / np.sqrt(2.0)
    inertia: tuple[float, ...] = CRAZYFLIE_INERTIA
    thrust_coefficient: float = 2.245365e-6 * 65535
    torque_to_thrust: float = 0.0008
    gravity: float = 9.81
    simulation_substeps: int = 4
    target_position_range: float = 1.0
    position_offset_range: float = 1.0
    attitude_range: float = 0.5
    velocity_range: float = 1.0
    rate_range: float = 2.0

    def __post_init__(self) -> None:
        positive = "control_rate_hz mass arm_length thrust_coefficient torque_to_thrust gravity"
        for name in [*positive.split(), "state_bound"]:
            if not getattr(self, name) > 0:
                raise ConfigError(f"CrazyflieConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("horizon", "simulation_substeps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"CrazyflieConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name, size in (("state_cost", 12), ("input_cost", 4), ("inertia", 9)):
            if len(getattr(self, name)) != size:
                raise ConfigError(f"CrazyflieConfig.{name} needs {size} entries")
        if min(self.state_cost) < 0 or min(self.input_cost) <= 0:
            raise ConfigError("CrazyflieConfig: state_cost must be >= 0 and input_cost > 0")
        ranges = (
            "target_position_range position_offset_range attitude_range velocity_range rate_range"
        )
        for name in ranges.split():
            if getattr(self, name) < 0:
                raise ConfigError(f"CrazyflieConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.attitude_range >= np.pi:
            raise ConfigError("CrazyflieConfig.attitude_range must be < pi (rad)")

    @property
    def hover_command(self) -> float:
        """``u_h = m g / (4 k_t)``: the command of each motor at hover."""
        return self.mass * self.gravity / (4.0 * self.thrust_coefficient)


def dynamics(config: CrazyflieConfig, s: NDArray[Any], u: NDArray[Any]) -> NDArray[Any]:
    """``ṡ`` of the 13-state model (the quaternion is normalised first)."""
    J = np.array(config.inertia).reshape(3, 3)
    kt, a = config.thrust_coefficient, config.arm_length
    km = config.torque_to_thrust * kt
    q = s[3:7] / np.sqrt(s[3:7] @ s[3:7])
    v, w = s[7:10], s[10:13]
    thrust = kt * (u[0] + u[1] + u[2] + u[3])
    torque = np.array(
        [
            a * kt * (-u[0] - u[1] + u[2] + u[3]),
            a * kt * (-u[0] + u[1] + u[2] - u[3]),
            km * (-u[0] + u[1] - u[2] + u[3]),
        ]
    )
    dq = 0.5 * attitude_jacobian(q) @ w
    dv = rotation_matrix(q)[:, 2] * (thrust / config.mass) - np.array([0.0, 0.0, config.gravity])
    dw = np.linalg.solve(J, torque - np.cross(w, J @ w))
    return np.concatenate([v, dq, dv, dw])


def hover_linearisation(config: CrazyflieConfig) -> tuple[FloatArray, FloatArray]:
    """``(A, B)`` (12×12, 12×4): the reduced RK4/ZOH hover linearisation (module docstring)."""
    dt = 1.0 / config.control_rate_hz
    s_hover = np.zeros(13)
    s_hover[3] = 1.0
    u_hover = np.full(4, config.hover_command)

    def step_state(s: NDArray[np.complex128]) -> NDArray[np.complex128]:
        return rk4(lambda x, u: dynamics(config, x, u), s, u_hover.astype(complex), dt)

    def step_input(u: NDArray[np.complex128]) -> NDArray[np.complex128]:
        return rk4(lambda x, v: dynamics(config, x, v), s_hover.astype(complex), u, dt)

    A13 = complex_step_jacobian(step_state, s_hover)
    B13 = complex_step_jacobian(step_input, u_hover)
    E = np.zeros((13, 12))
    E[:3, :3] = np.eye(3)
    E[3:7, 3:6] = attitude_jacobian(s_hover[3:7])
    E[7:, 6:] = np.eye(6)
    return E.T @ A13 @ E, E.T @ B13


class Crazyflie(Robot):
    """The Crazyflie hover MPC (module docstring): 12 states, 4 inputs, θ of size 15.

    θ = (x0 (12), hover position (3)). Layout tokens: one per physical quantity
    (position, attitude, velocity, body rates, target position), three
    entries each: the entries of one token share units and physics, and
    attention between tokens mirrors the couplings of the model (attitude ↔
    velocity ↔ position).
    """

    name = "crazyflie"
    nx = 12
    nu = 4

    def __init__(self, config: CrazyflieConfig | None = None) -> None:
        self.config = config or CrazyflieConfig()
        cfg = self.config
        self.A, self.B = hover_linearisation(cfg)
        Q, R = np.diag(cfg.state_cost), np.diag(cfg.input_cost)
        P = lqr(self.A, self.B, Q, R)[0] if cfg.terminal_cost == "lqr" else Q
        u_h = cfg.hover_command
        self.mpc = LinearMPC(
            self.A,
            self.B,
            Q,
            R,
            cfg.horizon,
            P=P,
            state_lower=np.full(12, -cfg.state_bound),
            state_upper=np.full(12, cfg.state_bound),
            input_lower=np.full(4, -u_h),
            input_upper=np.full(4, 1.0 - u_h),
            state_names=STATE_NAMES,
            input_names=INPUT_NAMES,
            name="crazyflie",
        )
        self.qp = self.mpc.condensed().compose(self._theta_map())
        names = (*tuple(f"x0[{s}]" for s in STATE_NAMES), "target[x]", "target[y]", "target[z]")
        tokens = ("position", "attitude", "velocity", "body_rates", "target_position")
        self.layout = ParameterLayout(
            names=names,
            groups={"initial_state": slice(0, 12), "reference": slice(12, 15)},
            tokens=tuple((t, (3 * i, 3 * i + 1, 3 * i + 2)) for i, t in enumerate(tokens)),
        )

    def _theta_map(self) -> FloatArray:
        """``M`` with θ_mpc = M θ: x0 passes through, each r_k = (target, 0, 0, 0)."""
        N = self.config.horizon
        M = np.zeros((self.mpc.n_params, 15))
        M[:12, :12] = np.eye(12)
        for k in range(1, N + 1):
            M[12 * k : 12 * k + 3, 12:15] = np.eye(3)
        return M

    @property
    def horizon(self) -> int:
        """MPC horizon ``N``."""
        return self.config.horizon

    @property
    def sampling_period(self) -> float:
        """Seconds between MPC steps: ``1 / control_rate_hz``."""
        return 1.0 / self.config.control_rate_hz

    @property
    def equilibrium(self) -> FloatArray:
        """The 13-state hover at the origin (``q = 1``, at rest)."""
        s = np.zeros(13)
        s[3] = 1.0
        return s

    def reduced_state(self, state: ArrayLike) -> FloatArray:
        """The 12 MPC states (r, φ, v, ω) of a 13-state simulator state."""
        s = np.asarray(state, dtype=float)
        if s.shape != (13,):
            raise InvalidParameterError(f"crazyflie state has shape {s.shape}, expected (13,)")
        return np.concatenate([s[:3], rodrigues_from_quaternion(s[3:7]), s[7:]])

    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        """θ = (reduced state, hover position); the origin when ``reference`` is omitted."""
        target = np.zeros(3) if reference is None else np.asarray(reference, dtype=float)
        if target.shape != (3,):
            raise InvalidParameterError(
                f"crazyflie reference is a (3,) position, got {target.shape}"
            )
        return np.concatenate([self.reduced_state(state), target])

    def state_signals(self) -> tuple[Signal, ...]:
        """The 13 simulator states; position, velocity and rates within ``±state_bound``."""
        b = self.config.state_bound
        return tuple(
            Signal(name, unit) if unit == "-" else Signal(name, unit, -b, b)
            for name, unit in SIMULATOR_STATES
        )

    def input_signals(self) -> tuple[Signal, ...]:
        """The four normalised motor commands, within [0, 1]."""
        return tuple(Signal(name, "-", 0.0, 1.0) for name in INPUT_NAMES)

    def first_input(self, z: ArrayLike, theta: ArrayLike) -> FloatArray:
        """Motor commands ``u_h + Δu_0``."""
        return self.config.hover_command + np.asarray(z, dtype=float)[:4]

    def step(self, state: ArrayLike, u: ArrayLike) -> FloatArray:
        """The nonlinear 13-state model over one period (RK4, ``u`` held); ``q`` renormalised.

        ``u`` is the four absolute motor commands in [0, 1] (``first_input``, or a
        controller's ``command``); others raise :class:`InvalidParameterError`.
        """
        s = np.asarray(state, dtype=float)
        if s.shape != (13,):
            raise InvalidParameterError(f"crazyflie step needs a (13,) state, got {s.shape}")
        u = self.check_input(u)
        cfg = self.config
        nxt = rk4(
            lambda x, v: dynamics(cfg, x, v), s, u, self.sampling_period, cfg.simulation_substeps
        )
        nxt[3:7] /= np.linalg.norm(nxt[3:7])
        return np.asarray(nxt, dtype=float)

    def _random_states(self, n: int, rng: np.random.Generator, centre: FloatArray) -> FloatArray:
        cfg = self.config
        states = np.zeros((n, 13))
        states[:, :3] = centre + rng.uniform(-1, 1, (n, 3)) * cfg.position_offset_range
        axes = rng.normal(size=(n, 3))
        angles = rng.uniform(0.0, cfg.attitude_range, n)
        for i in range(n):
            states[i, 3:7] = quaternion_from_axis_angle(axes[i], angles[i])
        states[:, 7:10] = rng.uniform(-1, 1, (n, 3)) * cfg.velocity_range
        states[:, 10:13] = rng.uniform(-1, 1, (n, 3)) * cfg.rate_range
        return states

    def initial_states(self, n: int, seed: int) -> FloatArray:
        """``(n, 13)`` states around the origin hover (the config's sampler ranges)."""
        return self._random_states(n, sampler_rng(n, seed), np.zeros(3))

    def sample(self, n: int, seed: int) -> FloatArray:
        """``(n, 15)`` θ: target uniform in the target box, state around it (config ranges)."""
        rng = sampler_rng(n, seed)
        targets = rng.uniform(-1, 1, (n, 3)) * self.config.target_position_range
        states = self._random_states(n, rng, targets)
        return np.array([self.theta(s, t) for s, t in zip(states, targets, strict=True)])
