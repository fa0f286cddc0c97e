"""The θ streams of the step benchmark: instances in the order a controller meets them.

A :class:`Stream` is a sequence of θ of one robot with the exact optimum z* of
each (DAQP, certified, polished onto its vertex), and a ``segment`` label per
step. Three kinds (:data:`STREAMS`):

``closed_loop``
    the test episodes of ``<data_dir>/closed_loop/<robot>`` (the dataset's split
    by episode), in time order, with their certified optima: a step's
    predecessor in the stream is the previous time step (or, at an episode's
    first step, the last step of the previous test episode).
``iid``
    the i.i.d. test split of ``<data_dir>/iid/<robot>``, in its stored order.
``closed_loop_switch``
    closed loops with reference switches, simulated here (:func:`switch_stream`):
    from a random initial state the MPC, solved exactly, runs on the robot's own
    dynamics while the reference (Upkie: target velocity; Crazyflie: hover
    position, drawn from the robot's i.i.d. sampler) changes every
    ``switch_period`` seconds. The first step of each reference is labelled
    ``switch`` (its predecessor tracked another target), the others ``track``.
    Robots without a reference in θ (Atlas) have no such stream.

The streams of the first two kinds label every step ``all``. Besides the labels,
:meth:`Stream.hard` marks the steps whose optimal active set is not the previous
step's shifted by one stage (and the episode starts, where a controller has no
previous set): the steps a controller's deadline sees.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError, SolverFailedError
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.range_space_data import shift_map
from tmpc.robots.base import Robot

__all__ = ["STREAMS", "Stream", "dataset_stream", "has_reference", "switch_stream"]

FloatArray = NDArray[np.float64]

#: A row is active at z* when its slack is at most this times ``max(1, |h_i|)`` (z* is a
#: certified vertex: its active rows hold to rounding, the others by far more).
ACTIVE_SLACK = 1e-7
#: Stream kinds, and the protocol of the data and models each one uses.
STREAMS = {"closed_loop": "closed_loop", "iid": "iid", "closed_loop_switch": "closed_loop"}


@dataclass(frozen=True)
class Stream:
    """θ in the order a controller meets them, with their exact optima.

    Attributes
    ----------
    robot:
        Robot name.
    kind:
        One of :data:`STREAMS`.
    thetas:
        ``(k, d)`` parameters, in stream order.
    z_star:
        ``(k, n)`` their exact optima.
    segment:
        ``(k,)`` label of each step (``all``; ``switch`` / ``track`` for switch streams).
    start:
        ``(k,)`` True at the first step of an episode (a controller is reset there:
        it knows a new episode starts); ``None``: only the first step starts one.
    """

    robot: str
    kind: str
    thetas: FloatArray
    z_star: FloatArray
    segment: NDArray[np.str_]
    start: NDArray[np.bool_] | None = None

    def starts(self) -> NDArray[np.bool_]:
        """``(k,)`` the episode starts (:attr:`start`, or the first step only)."""
        if self.start is not None:
            return np.asarray(self.start, dtype=bool)
        first = np.zeros(len(self), dtype=bool)
        first[:1] = True
        return first

    def __len__(self) -> int:
        return int(self.thetas.shape[0])

    def active_sets(self, qp: ParametricQP) -> NDArray[np.bool_]:
        """``(k, m)`` the optimal active set of each step: rows of ``qp`` at θ whose slack
        at z* is at most :data:`ACTIVE_SLACK` (relative to ``max(1, |h_i|)``)."""
        sets = np.zeros((len(self), qp.m), dtype=bool)
        for i, (theta, z) in enumerate(zip(self.thetas, self.z_star, strict=True)):
            h = qp.h0 + qp.h_theta @ theta
            sets[i] = h - qp.G @ z <= ACTIVE_SLACK * np.maximum(1.0, np.abs(h))
        return sets

    def hard(self, qp: ParametricQP) -> NDArray[np.bool_]:
        """``(k,)`` True where the optimal active set is not the previous step's shifted by
        one stage (:func:`~tmpc.qp.range_space_data.shift_map`), and at episode starts."""
        sets = self.active_sets(qp)
        hard = self.starts().copy()
        hard[1:] |= np.any(sets[1:] != sets[:-1][:, shift_map(qp.rows)], axis=1)
        return hard

    def rows(self) -> list[FloatArray]:
        """The θ as a list of contiguous ``(d,)`` arrays (indexing costs no view per call)."""
        return [np.ascontiguousarray(theta) for theta in self.thetas]


def dataset_stream(data_dir: Path, robot: str, kind: str, n: int, split_seed: int = 0) -> Stream:
    """The first ``n`` test instances of ``<data_dir>/<kind>/<robot>`` in stream order (the
    split's index order: on closed-loop data episode by episode, step by step)."""
    from tmpc.experiments.sweep_setup import load_test_split

    if kind not in ("closed_loop", "iid"):
        raise ConfigError(f"dataset streams are closed_loop or iid, got {kind!r}")
    dataset, test = load_test_split(data_dir, kind, robot, split_seed, n)
    segment = np.full(test.size, "all")
    start = dataset.steps[test] == 0 if kind == "closed_loop" else None
    return Stream(robot, kind, dataset.theta[test], dataset.z[test], segment, start)


def has_reference(robot: Robot) -> bool:
    """True when the robot's θ holds a reference (a ``reference`` group in its layout)."""
    return "reference" in robot.layout.groups


def _exact(robot: Robot, theta: FloatArray) -> FloatArray:
    """The exact optimum at θ (DAQP, certified, polished onto its vertex)."""
    from tmpc.datasets.chunks import certified_solve

    solution, failed, _ = certified_solve(robot.qp.instantiate(theta), ("daqp",), "default")
    if solution is None or solution.x is None:
        raise SolverFailedError(
            f"{robot.name}: DAQP certified no optimum on a reference-switch stream "
            f"({failed}); try another seed or a longer switch_period"
        )
    return solution.x


def switch_stream(robot: Robot, n: int, switch_period: float, seed: int = 0) -> Stream:
    """``n`` steps of one closed loop whose reference changes every ``switch_period`` s.

    The reference of each segment is the reference part of one θ of the robot's
    i.i.d. sampler (seeded by ``seed``); the loop starts at rest at the robot's
    ``equilibrium`` (balancing, hovering; the origin for a robot without one), the
    task of an operator who sends a new target now and then. (A random initial
    state of the box can be a fall the MPC cannot stop — e.g. Upkie pitching at
    −2.9 rad/s — and the stream would then be a diverging trajectory, not
    reference tracking.)
    """
    if not has_reference(robot):
        raise ConfigError(f"{robot.name} has no reference in θ: it has no switch stream")
    steps = max(1, round(switch_period / robot.sampling_period))
    segments = -(-n // steps)
    references = robot.sample(segments, seed)[:, robot.layout.groups["reference"]]
    rest = getattr(robot, "equilibrium", None)  # a robot without one: the origin
    start = robot.initial_states(1, seed)[0]
    state = np.zeros_like(start) if rest is None else np.asarray(rest, dtype=float).copy()
    thetas, decisions, labels = [], [], []
    for k in range(segments):
        length = min(steps, n - k * steps)
        loop = robot.simulate(state, lambda theta: _exact(robot, theta), length, references[k])
        thetas.append(loop.thetas)
        decisions.append(loop.decisions)
        labels += ["switch"] + ["track"] * (length - 1)
        state = loop.states[-1]
    return Stream(
        robot.name, "closed_loop_switch", np.concatenate(thetas), np.concatenate(decisions),
        np.array(labels),
    )  # fmt: skip
