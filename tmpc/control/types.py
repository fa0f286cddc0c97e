"""Settings and results of the execution loop (:class:`tmpc.control.loop.TransformerMPC`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError
from tmpc.qp.certificate import PROFILES, Certificate

__all__ = [
    "ACTIVE_SET_SOLVERS",
    "LOOSE_ACTIVE",
    "PATHS",
    "WORKING_SET_THRESHOLD",
    "Answer",
    "PipelineConfig",
    "Result",
    "Timing",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: How an answer was obtained: the first reduced solve, after repair rounds,
#: by the full QP, or by the analytic KKT path.
PATHS = ("reduced", "repaired", "full", "analytic")
WORKING_SET_THRESHOLD = 0.5
#: Backends whose answers are vertices of the active set they report (exact up to
#: rounding); answers of the others (interior-point, ADMM, and HiGHS, whose QP
#: solver stops at tolerances that leave |z - z*| ~ 1e-6) are polished.
ACTIVE_SET_SOLVERS = frozenset({"daqp", "qpoases", "quadprog"})
#: Slack (relative to 1 + |h_i|) under which a row of an *uncertified* full answer
#: is taken into the working set when polishing it.
LOOSE_ACTIVE = 1e-4

#: (x, y, y_eq, certificate) of a certified answer of the original QP.
Answer = tuple[FloatArray, FloatArray, "FloatArray | None", Certificate]


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of the execution loop.

    Attributes
    ----------
    solver:
        Backend for the reduced and the full QP (one of ``tmpc.solvers.SOLVERS``
        or an installed extra).
    max_repair_rounds:
        Re-solves with violated rows added back before falling back to the full QP.
    use_warm_start:
        Pass the predicted z to backends that consume a primal start.
    use_working_set:
        Pass rows with probability >= 0.5 as initial working set (DAQP, qpOASES).
    analytic:
        Try the analytic KKT path (paper Section III-D) first.
    hot_fallback:
        Where the analytic path is off or declines, solve the *full* QP through
        the backend's persistent workspace (``adapter.sequence()``: DAQP's
        ``Model`` with ``P`` factored once, qpOASES' hot start) instead of the
        reduced QP, started from the rows with probability >= 0.5 (DAQP uses
        them; qpOASES' hot start begins from its previous working set). The
        answer is the full QP's, so no repair is needed; it is certified like
        every other, and a failure falls back to the cold full solve. Keeps
        solver state between calls: one pipeline per thread.
    kkt_cache_size:
        Factorisations of distinct active sets kept by the analytic path.
    polish:
        Turn certified answers of interior-point / ADMM backends into the exact
        solution on their active set (a KKT solve, :mod:`tmpc.qp.polish`), kept only
        when it certifies too. Their raw answers are ε-optimal: certified
        residuals of 1e-6 can still leave |z − z*| ≈ 1e-3 on ill-conditioned
        MPC Hessians. Also rescues a full answer that narrowly fails certification.
    tolerances:
        Name of the certification profile (``tmpc.qp.certificate.PROFILES``).
    settings:
        Backend settings passed to the adapter (overriding its defaults).
    """

    solver: str = "daqp"
    max_repair_rounds: int = 2
    use_warm_start: bool = True
    use_working_set: bool = True
    analytic: bool = False
    hot_fallback: bool = False
    kkt_cache_size: int = 512
    polish: bool = True
    tolerances: str = "default"
    settings: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.max_repair_rounds < 0:
            raise ConfigError(f"max_repair_rounds must be >= 0, got {self.max_repair_rounds}")
        if self.kkt_cache_size < 0:
            raise ConfigError(f"kkt_cache_size must be >= 0, got {self.kkt_cache_size}")
        if self.tolerances not in PROFILES:
            raise ConfigError(
                f"tolerances must be one of {', '.join(PROFILES)}, got {self.tolerances!r}"
            )


@dataclass
class Timing:
    """Seconds spent in each stage of one :meth:`TransformerMPC.solve` call.

    Attributes
    ----------
    inference:
        The predictor's forward pass.
    build:
        Instantiating the QP for θ and extracting the reduced QP.
    solve:
        The first reduced solve (adapter setup + backend), or the analytic solve.
        For a set whose solution map is cached, the analytic path is one
        compiled call that also builds ``q(θ), h(θ)`` and computes the
        certificate's residuals: its whole cost is counted here (``build`` and
        ``verify`` stay 0 when it is accepted).
    verify:
        Certifying the first reduced answer against the original QP.
    repair:
        Repair rounds: building, solving and certifying the enlarged QPs.
    full:
        The fallback full solve and its certificate.
    polish:
        Polishing the final answer (interior-point / ADMM backends only).
    """

    inference: float = 0.0
    build: float = 0.0
    solve: float = 0.0
    verify: float = 0.0
    repair: float = 0.0
    full: float = 0.0
    polish: float = 0.0

    @property
    def total(self) -> float:
        """End-to-end seconds (the sum of the stages)."""
        return (
            self.inference + self.build + self.solve + self.verify + self.repair + self.full
            + self.polish
        )  # fmt: skip


@dataclass
class Result:
    """A certified answer of :meth:`TransformerMPC.solve`.

    Attributes
    ----------
    x:
        ``(n,)`` optimal decision vector of the original QP.
    y:
        ``(m,)`` inequality duals in the original row order (zero on removed rows).
    y_eq:
        ``(p,)`` equality duals, or ``None``.
    path:
        One of :data:`PATHS`.
    kept:
        ``(m,)`` rows of the last reduced QP (all rows for the full path).
    predicted:
        ``(m,)`` rows the predictor kept.
    rounds:
        Repair rounds performed.
    iterations:
        Backend iterations, summed over the solves.
    timing:
        The per-stage :class:`Timing`.
    certificate:
        Certificate of ``(x, y, y_eq)`` for the original QP (always optimal).
    reduced_solve_time:
        Adapter time of the first reduced solve alone (the paper's t_RMPC).
    """

    x: FloatArray
    y: FloatArray
    y_eq: FloatArray | None
    path: str
    kept: BoolArray
    predicted: BoolArray
    rounds: int
    iterations: int
    timing: Timing
    certificate: Certificate
    reduced_solve_time: float = 0.0

    @property
    def rows_kept(self) -> int:
        """Number of rows of the first reduced QP."""
        return int(self.predicted.sum())
