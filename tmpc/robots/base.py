"""What every robot provides: its parametric QP, samplers, layout and simulator.

A :class:`Robot` wraps one MPC problem of the paper. ``robot.qp`` is the
:class:`~tmpc.qp.parametric.ParametricQP` whose parameter θ the datasets sample and the
models read; ``robot.layout`` says what each entry of θ is (and how entries
group into transformer tokens); ``robot.simulate`` closes the loop on the
robot's own dynamics (nonlinear where it has them).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.qp.parametric import ParametricQP

__all__ = [
    "INPUT_LIMIT_TOLERANCE",
    "ClosedLoop",
    "Controller",
    "ParameterLayout",
    "Robot",
    "Signal",
    "check_count",
    "check_seed",
    "sampler_rng",
]

FloatArray = NDArray[np.float64]

#: A controller maps θ to the optimal decision vector z of ``robot.qp``
#: (``tmpc.StepController`` and ``tmpc.TransformerMPC`` are such callables);
#: :meth:`Robot.simulate` turns z into the absolute command with ``first_input``.
Controller = Callable[[FloatArray], FloatArray]

#: How far (relative to ``max(1, |limit|)``) an input may pass a limit of
#: :meth:`Robot.input_signals` and still be applied, clipped to it: the rounding of
#: an exact MPC answer on its bound. Farther out, :meth:`Robot.step` refuses it.
INPUT_LIMIT_TOLERANCE = 1e-6


def check_count(n: object, name: str = "n") -> None:
    """Raise :class:`InvalidParameterError` unless ``n`` is a positive integer (not a bool)."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n <= 0:
        raise InvalidParameterError(
            f"{name} must be a positive integer, got {n!r}; pass e.g. {name}=10"
        )


def check_seed(seed: object) -> None:
    """Raise :class:`InvalidParameterError` unless ``seed`` is an integer >= 0 (not a bool).

    The samplers pass it to ``numpy.random.default_rng``; an explicit seed keeps
    every draw reproducible (same seed, same samples).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidParameterError(
            f"seed must be an integer >= 0, got {type(seed).__name__} {seed!r}; "
            "pass e.g. seed=0 (the same seed gives the same samples)"
        )


def sampler_rng(n: int, seed: int) -> np.random.Generator:
    """The generator a sampler draws ``n`` samples from: ``numpy.random.default_rng(seed)``.

    ``n`` and ``seed`` are checked first (:func:`check_count`, :func:`check_seed`).
    """
    check_count(n)
    check_seed(seed)
    return np.random.default_rng(seed)


@dataclass(frozen=True)
class ParameterLayout:
    """The meaning of each entry of θ.

    Attributes
    ----------
    names:
        One name per entry of θ, e.g. ``"x0[3]"`` or ``"target_velocity"``.
    groups:
        Named contiguous slices of θ: at least ``"initial_state"``; usually
        ``"reference"`` too.
    tokens:
        A partition of θ's indices into tokens for attention models: each
        token is ``(name, indices)``, e.g. one token per joint ``(q_j, v_j)``
        for Atlas, one per physical quantity for the Crazyflie.
    """

    names: tuple[str, ...]
    groups: dict[str, slice]
    tokens: tuple[tuple[str, tuple[int, ...]], ...]

    def __post_init__(self) -> None:
        covered = sorted(i for _, indices in self.tokens for i in indices)
        if covered != list(range(len(self.names))):
            raise ConfigError("ParameterLayout.tokens must partition the indices of θ")
        if "initial_state" not in self.groups:
            raise ConfigError("ParameterLayout.groups needs an 'initial_state' slice")

    @property
    def size(self) -> int:
        """Dimension of θ."""
        return len(self.names)


@dataclass(frozen=True)
class Signal:
    """One simulator state or applied input of a robot, as plots and tables name it.

    Attributes
    ----------
    name:
        Physical name, e.g. ``"pitch"`` or ``"tau[l_leg_kny]"``.
    unit:
        Unit, e.g. ``"rad"``, ``"m/s"``, ``"N m"``; ``"-"`` for a dimensionless one.
    lower, upper:
        Bounds the MPC imposes on it, in ``unit`` (infinite when none).
    """

    name: str
    unit: str
    lower: float = -np.inf
    upper: float = np.inf


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop run of a controller on a robot's dynamics.

    Attributes
    ----------
    states:
        ``(steps + 1, n_sim)`` simulated states (the simulator's own
        coordinates, e.g. the Crazyflie's 13-state quaternion model).
    inputs:
        ``(steps, nu)`` inputs applied (absolute, e.g. motor commands).
    thetas:
        ``(steps, d)`` the MPC parameter at each step.
    decisions:
        ``(steps, n)`` the decision vectors the controller returned.
    solve_times:
        ``(steps,)`` seconds the controller took per step (wall clock).
    sampling_period:
        Seconds between steps.
    """

    states: FloatArray
    inputs: FloatArray
    thetas: FloatArray
    decisions: FloatArray
    solve_times: FloatArray
    sampling_period: float

    @property
    def times(self) -> FloatArray:
        """``(steps + 1,)`` time stamps in seconds."""
        return np.arange(self.states.shape[0], dtype=np.float64) * self.sampling_period


class Robot(ABC):
    """Base class of the paper's three robots (see :mod:`tmpc.robots`).

    Subclasses set :attr:`name`, :attr:`config`, :attr:`qp`, :attr:`layout`
    and implement the abstract methods.
    """

    name: str
    config: Any
    qp: ParametricQP
    layout: ParameterLayout

    @property
    def n_params(self) -> int:
        """Dimension of θ."""
        return self.qp.n_params

    @property
    def nu(self) -> int:
        """Entries of the applied input (``robot.step``'s ``u``); also the inputs per stage."""
        signals = self.input_signals()
        if not signals:
            raise ConfigError(f"{self.name}: the robot documents no inputs (input_signals)")
        return len(signals)

    @cached_property
    def _input_limits(
        self,
    ) -> tuple[tuple[Signal, ...], FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`input_signals`, their limits, and the limits widened by the tolerance
        (computed once: :meth:`check_input` runs at every simulated step)."""
        signals = self.input_signals()
        lower = np.array([s.lower for s in signals], dtype=float)
        upper = np.array([s.upper for s in signals], dtype=float)
        with np.errstate(invalid="ignore"):  # inf limits: inf slack, never outside
            below_by = lower - INPUT_LIMIT_TOLERANCE * np.maximum(1.0, np.abs(lower))
            above_by = upper + INPUT_LIMIT_TOLERANCE * np.maximum(1.0, np.abs(upper))
        return signals, lower, upper, below_by, above_by

    def check_input(self, u: ArrayLike) -> FloatArray:
        """``u`` as the ``(nu,)`` float input :meth:`step` applies, or a tmpc error.

        A robot whose :meth:`input_signals` are not documented gets only the NaN/inf
        check. Raises :class:`InvalidParameterError` for a wrong size, NaN/inf entries or an
        entry beyond a limit of :meth:`input_signals` by more than
        :data:`INPUT_LIMIT_TOLERANCE`; an entry within that tolerance is clipped to
        the limit.
        """
        values = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(values)):
            raise InvalidParameterError(f"{self.name}: the input {values} has NaN/inf entries")
        signals, lower, upper, below_by, above_by = self._input_limits
        if not signals:  # a robot that documents no inputs: only finiteness is checked
            return values
        if values.shape != (len(signals),):
            raise InvalidParameterError(
                f"{self.name}: the input has shape {values.shape}, expected ({len(signals)},) "
                f"({', '.join(s.name for s in signals)}); in closed loop apply "
                "controller.command(θ), the absolute command"
            )
        outside = (values < below_by) | (values > above_by)
        if np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            signal = signals[i]
            raise InvalidParameterError(
                f"{self.name}: input {signal.name} = {values[i]:.6g} {signal.unit} is outside "
                f"its limits [{signal.lower:.6g}, {signal.upper:.6g}]; {self.name}.step takes "
                "absolute commands: in closed loop apply controller.command(θ), not the QP's "
                "first-stage inputs (a deviation for robots whose QP is in deviation "
                "coordinates)"
            )
        return np.clip(values, lower, upper)

    def state_signals(self) -> tuple[Signal, ...]:
        """Name and unit of each entry of the simulator state (``()``: not documented)."""
        return ()

    def input_signals(self) -> tuple[Signal, ...]:
        """Name, unit and bounds of each entry of the applied input (``()``: not documented)."""
        return ()

    @abstractmethod
    def sample(self, n: int, seed: int) -> FloatArray:
        """``(n, d)`` parameters drawn from the documented default distribution.

        ``n`` is a positive integer and ``seed`` an integer >= 0 (implementations
        draw from :func:`sampler_rng`, which checks both).
        """

    @abstractmethod
    def theta(self, state: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        """θ for a simulator state (and a reference; the default one when omitted)."""

    @abstractmethod
    def first_input(self, z: ArrayLike, theta: ArrayLike) -> FloatArray:
        """The absolute input applied to the robot from the decision vector ``z``."""

    @abstractmethod
    def step(self, state: ArrayLike, u: ArrayLike) -> FloatArray:
        """The simulator state one sampling period later under input ``u``."""

    @abstractmethod
    def initial_states(self, n: int, seed: int) -> FloatArray:
        """``(n, n_sim)`` simulator states to start closed loops from (``n``, ``seed`` as
        in :meth:`sample`)."""

    @property
    @abstractmethod
    def sampling_period(self) -> float:
        """Seconds between MPC steps."""

    def simulate(
        self,
        x0: ArrayLike,
        controller: Controller,
        steps: int,
        reference: ArrayLike | None = None,
    ) -> ClosedLoop:
        """Run ``controller`` in closed loop for ``steps`` steps from ``x0``.

        At each step θ = ``theta(state, reference)``, ``z = controller(θ)`` (a
        ``tmpc.StepController`` or ``tmpc.TransformerMPC`` directly, or any function
        θ → z), the absolute command ``u = first_input(z, θ)`` and ``state = step(state,
        u)``. A controller with a ``reset`` method is reset first (a new episode).
        """
        check_count(steps, "steps")
        state = np.asarray(x0, dtype=float).copy()
        reset = getattr(controller, "reset", None)
        if callable(reset):  # a stateful controller starts the episode afresh
            reset()
        states, inputs, thetas, decisions, times = [state], [], [], [], []
        for _ in range(steps):
            theta = self.theta(state, reference)
            start = time.perf_counter()
            answer = controller(theta)
            times.append(time.perf_counter() - start)
            z = self._decision(answer)
            u = self.check_input(self.first_input(z, theta))  # as applied (limits checked)
            state = self.step(state, u)
            if not np.all(np.isfinite(state)):
                raise InvalidParameterError(
                    f"{self.name}: the simulated state diverged to NaN/inf; the controller "
                    "returned an input the dynamics cannot integrate"
                )
            states.append(state)
            inputs.append(u)
            thetas.append(theta)
            decisions.append(z)
        return ClosedLoop(
            np.array(states),
            np.array(inputs),
            np.array(thetas),
            np.array(decisions),
            np.array(times),
            self.sampling_period,
        )

    def _decision(self, answer: object) -> FloatArray:
        """The controller's answer as the ``(n,)`` decision vector z, or a tmpc error."""
        expected = (self.qp.n,)
        try:
            z = np.asarray(answer, dtype=float)
        except (TypeError, ValueError):
            z = None
        if z is None or z.shape != expected:
            got = f"shape {z.shape}" if z is not None else type(answer).__name__
            raise InvalidParameterError(
                f"{self.name}.simulate: the controller returned {got}, expected the QP's "
                f"decision vector z of shape {expected}; pass the controller itself "
                "(robot.simulate(x0, controller, steps)), not its step method, or a function "
                "θ → z"
            )
        return z

    def sample_closed_loop(
        self, n: int, seed: int, controller: Controller, episode_steps: int = 50
    ) -> FloatArray:
        """``(n, d)`` parameters visited by ``controller`` from random initial states.

        Episodes of ``episode_steps`` start from :meth:`initial_states`; their θ
        are concatenated and the first ``n`` returned: the distribution an MPC
        meets in use.
        """
        check_count(n)
        check_seed(seed)
        check_count(episode_steps, "episode_steps")
        episodes = -(-n // episode_steps)
        thetas = [
            self.simulate(x0, controller, episode_steps).thetas
            for x0 in self.initial_states(episodes, seed)
        ]
        return np.concatenate(thetas)[:n]
