r"""Upkie balancing on its wheels: the wheeled inverted pendulum MPC of its balancer.

**Model** (S. Caron, *Wheeled inverted pendulum model*; qpmpc's
``WheeledInvertedPendulum``). State :math:`x = (r, θ, \dot r, \dot θ)`:
ground position (m), base pitch (rad, 0 upright), ground velocity (m/s),
pitch rate (rad/s); input: the ground acceleration :math:`\ddot r` (m/s²).
A point mass at distance :math:`\ell` above the wheel axle (a cart-pole whose
cart is driven in acceleration):

.. math::

    \ddot θ = ω^2 \left(\sin θ - \frac{\ddot r}{g} \cos θ\right),\qquad
    ω = \sqrt{g / \ell}.

Linearised at the upright equilibrium and discretised exactly with the input
held over :math:`T` (:math:`c = \cosh ωT`, :math:`s = \sinh ωT`):

.. math::

    A = \begin{bmatrix}1&0&T&0\\0&c&0&s/ω\\0&0&1&0\\0&ωs&0&c\end{bmatrix},\qquad
    B = \begin{bmatrix}T^2/2\\(1 - c)/g\\T\\-ωs/g\end{bmatrix}.

**MPC**, built as qpmpc's ``MPCQP`` builds it (condensed, inputs only):
:math:`Q = w_s I`, terminal :math:`P = w_T I`, :math:`R = w_u I`, one
two-sided input box :math:`|\ddot r_k| \le a_{max}` per stage (upper row
first), the stage state cost on :math:`x_1..x_{N-1}` and the terminal cost on
:math:`x_N` (the cost of the given :math:`x_0` is a constant). The reference
follows the Upkie balancer: for a target ground velocity :math:`v`,
:math:`r_k = (r_0 + k T v, 0, v, 0)`. θ = (x0, v), 5 values. With the
WHLIPBAL parameters (``length=0.58, horizon=50, sampling_period=0.02``,
weights 10 / 1 / 1e-3) this reproduces the P, G, h of qpbenchmark's WHLIPBAL
problems exactly, and their q for the θ of each snapshot (tests).

The QP is invariant to :math:`r_0` (the reference moves with it) and depends
on :math:`\dot r_0` and :math:`v` only through :math:`\dot r_0 - v`: θ keeps
the physical quantities, and a learned model sees that invariance in the data.

**Simulation**: the nonlinear pendulum above integrated by RK4 with
``simulation_substeps`` sub-steps, the ground acceleration held.

**Note on the paper.** The paper states "15 states and 7 inputs" for Upkie. No
public Upkie model has that size: the Upkie balancer, the ProxQP paper's
experiment and qpbenchmark's WHLIPBAL problems all use this 4-state, 1-input
wheeled inverted pendulum, which is what tmpc reproduces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.robots.base import ParameterLayout, Robot, Signal, sampler_rng
from tmpc.robots.rigid import rk4

__all__ = ["GRAVITY", "Upkie", "UpkieConfig", "whlipbal_config"]

FloatArray = NDArray[np.float64]

#: Gravity used by qpmpc's wheeled inverted pendulum (m/s²).
GRAVITY = 9.81
STATE_NAMES = ("ground_position", "pitch", "ground_velocity", "pitch_rate")
STATE_UNITS = ("m", "rad", "m/s", "rad/s")


@dataclass(frozen=True)
class UpkieConfig:
    """Configuration of the Upkie balancer MPC (defaults: Upkie's MPC balancer).

    Attributes
    ----------
    length:
        Pendulum length from wheel axle to centre of mass (m); 0.58 on Upkie.
    max_ground_accel:
        Bound on ``|r̈|`` (m/s²).
    horizon:
        Number of MPC steps ``N``.
    sampling_period:
        Seconds per MPC step ``T``.
    terminal_cost_weight, stage_state_cost_weight, stage_input_cost_weight:
        ``w_T``, ``w_s``, ``w_u`` (dimensionless weights of ``½|x_N - r_N|²``,
        ``½|x_k - r_k|²`` and ``½ r̈_k²``); the balancer uses 1, 1e-3, 1e-3.
    simulation_substeps:
        RK4 sub-steps per sampling period of the nonlinear simulator.
    pitch_range:
        Sampled initial pitch uniform in ``[-a, a]`` (rad).
    pitch_rate_range:
        Sampled pitch rate uniform in ``[-a, a]`` (rad/s).
    ground_velocity_range:
        Sampled ground velocity uniform in ``[-a, a]`` (m/s).
    ground_position_range:
        Sampled ground position uniform in ``[-a, a]`` (m; the QP does not depend on it).
    target_velocity_range:
        Sampled target ground velocity uniform in ``[-a, a]`` (m/s).
    """

    length: float = 0.58
    max_ground_accel: float = 10.0
    horizon: int = 50
    sampling_period: float = 0.02
    terminal_cost_weight: float = 1.0
    stage_state_cost_weight: float = 1e-3
    stage_input_cost_weight: float = 1e-3
    simulation_substeps: int = 10
    pitch_range: float = 0.3
    pitch_rate_range: float = 3.0
    ground_velocity_range: float = 1.0
    ground_position_range: float = 1.0
    target_velocity_range: float = 1.0

    def __post_init__(self) -> None:
        for name in ("length", "max_ground_accel", "sampling_period", "stage_input_cost_weight"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"UpkieConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("terminal_cost_weight", "stage_state_cost_weight"):
            if getattr(self, name) < 0:
                raise ConfigError(f"UpkieConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("horizon", "simulation_substeps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"UpkieConfig.{name} must be >= 1, got {getattr(self, name)}")
        ranges = (
            "pitch_range pitch_rate_range ground_velocity_range ground_position_range "
            "target_velocity_range"
        )
        for name in ranges.split():
            if getattr(self, name) < 0:
                raise ConfigError(f"UpkieConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.pitch_range >= np.pi / 2:
            raise ConfigError(
                "UpkieConfig.pitch_range must be < pi/2 (the pendulum would lie down)"
            )

    @property
    def omega(self) -> float:
        """Natural frequency ``ω = sqrt(g / length)`` (1/s)."""
        return float(np.sqrt(GRAVITY / self.length))


def whlipbal_config() -> UpkieConfig:
    """The parameters of qpbenchmark's WHLIPBAL problems (mpc_qpbenchmark/PROVENANCE.md)."""
    return UpkieConfig(
        length=0.58,
        max_ground_accel=10.0,
        horizon=50,
        sampling_period=0.02,
        terminal_cost_weight=10.0,
        stage_state_cost_weight=1.0,
        stage_input_cost_weight=1e-3,
    )


def discrete_model(config: UpkieConfig) -> tuple[FloatArray, FloatArray]:
    """``(A, B)`` of the linearised pendulum, exact zero-order-hold discretisation."""
    T, w = config.sampling_period, config.omega
    c, s = np.cosh(T * w), np.sinh(T * w)
    A = np.array(
        [[1.0, 0.0, T, 0.0], [0.0, c, 0.0, s / w], [0.0, 0.0, 1.0, 0.0], [0.0, w * s, 0.0, c]]
    )
    B = np.array([[T * T / 2.0], [(1.0 - c) / GRAVITY], [T], [-w * s / GRAVITY]])
    return A, B


class Upkie(Robot):
    """Upkie's wheeled inverted pendulum balancer (module docstring): 4 states, 1 input.

    θ = (r, θ, ṙ, θ̇, target ground velocity). Layout tokens: one per entry
    (the four state entries and the target velocity) — each is a different
    physical quantity, and with five scalars a token per scalar lets attention
    weigh each one (the pitch and pitch rate decide saturation, the position
    none).
    """

    name = "upkie"
    nx = 4
    nu = 1

    def __init__(self, config: UpkieConfig | None = None) -> None:
        self.config = config or UpkieConfig()
        cfg = self.config
        self.A, self.B = discrete_model(cfg)
        self.mpc = LinearMPC(
            self.A,
            self.B,
            cfg.stage_state_cost_weight * np.eye(4),
            cfg.stage_input_cost_weight * np.eye(1),
            cfg.horizon,
            P=cfg.terminal_cost_weight * np.eye(4),
            input_lower=np.array([-cfg.max_ground_accel]),
            input_upper=np.array([cfg.max_ground_accel]),
            state_names=STATE_NAMES,
            input_names=("ground_accel",),
            name="upkie",
        )
        self.qp = self.mpc.condensed().compose(self._theta_map())
        names = (*tuple(f"x0[{s}]" for s in STATE_NAMES), "target_ground_velocity")
        self.layout = ParameterLayout(
            names=names,
            groups={"initial_state": slice(0, 4), "reference": slice(4, 5)},
            tokens=tuple((name, (i,)) for i, name in enumerate((*STATE_NAMES, "target_velocity"))),
        )

    def _theta_map(self) -> FloatArray:
        """``M`` with θ_mpc = M θ: ``r_k = (r_0 + k T v, 0, v, 0)``."""
        N, T = self.config.horizon, self.config.sampling_period
        M = np.zeros((self.mpc.n_params, 5))
        M[:4, :4] = np.eye(4)
        for k in range(1, N + 1):
            M[4 * k, 0] = 1.0
            M[4 * k, 4] = k * T
            M[4 * k + 2, 4] = 1.0
        return M

    @property
    def horizon(self) -> int:
        """MPC horizon ``N``."""
        return self.config.horizon

    @property
    def sampling_period(self) -> float:
        """Seconds between MPC steps."""
        return self.config.sampling_period

    @property
    def equilibrium(self) -> FloatArray:
        """The upright state at rest at the origin."""
        return np.zeros(4)

    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        """θ = (state, target ground velocity); velocity 0 (balance in place) by default."""
        x = np.asarray(state, dtype=float)
        if x.shape != (4,):
            raise InvalidParameterError(f"upkie state has shape {x.shape}, expected (4,)")
        v = 0.0 if reference is None else np.asarray(reference, dtype=float)
        if np.size(v) != 1:
            raise InvalidParameterError(
                f"upkie reference is one target ground velocity (m/s), got shape {np.shape(v)}"
            )
        return np.concatenate([x, np.ravel(v)])

    def state_signals(self) -> tuple[Signal, ...]:
        """The four pendulum states (module docstring), unbounded."""
        return tuple(Signal(n, u) for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True))

    def input_signals(self) -> tuple[Signal, ...]:
        """The ground acceleration, within ``±max_ground_accel``."""
        a = self.config.max_ground_accel
        return (Signal("ground_accel", "m/s²", -a, a),)

    def first_input(self, z: ArrayLike, theta: ArrayLike) -> FloatArray:
        """The ground acceleration of the first stage (m/s²)."""
        return np.asarray(z, dtype=float)[:1].copy()

    def _derivative(self, x: FloatArray, u: FloatArray) -> FloatArray:
        w2 = self.config.omega**2
        accel = u[0]
        pitch_accel = w2 * (np.sin(x[1]) - accel / GRAVITY * np.cos(x[1]))
        return np.array([x[2], x[3], accel, pitch_accel])

    def step(self, state: ArrayLike, u: ArrayLike) -> FloatArray:
        """The nonlinear pendulum one sampling period later (RK4, acceleration held)."""
        x = np.asarray(state, dtype=float)
        u = self.check_input(np.asarray(u, dtype=float).reshape(-1))  # (1,), within ±a_max
        if x.shape != (4,):
            raise InvalidParameterError(f"upkie state has shape {x.shape}, expected (4,)")
        cfg = self.config
        return np.asarray(rk4(self._derivative, x, u, cfg.sampling_period, cfg.simulation_substeps))

    def _states(self, n: int, rng: np.random.Generator) -> FloatArray:
        cfg = self.config
        ranges = np.array(
            [
                cfg.ground_position_range,
                cfg.pitch_range,
                cfg.ground_velocity_range,
                cfg.pitch_rate_range,
            ]
        )
        return rng.uniform(-1.0, 1.0, (n, 4)) * ranges

    def initial_states(self, n: int, seed: int) -> FloatArray:
        """``(n, 4)`` states drawn from the config's uniform ranges."""
        return self._states(n, sampler_rng(n, seed))

    def sample(self, n: int, seed: int) -> FloatArray:
        """``(n, 5)`` θ: states and target velocities uniform in the config's ranges."""
        rng = sampler_rng(n, seed)
        states = self._states(n, rng)
        targets = rng.uniform(-1.0, 1.0, (n, 1)) * self.config.target_velocity_range
        return np.hstack([states, targets])
