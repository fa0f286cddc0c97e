"""Settings, records and results of the execution loop (:class:`tmpc.control.loop.TransformerMPC`).

* :class:`PipelineConfig` — the settings;
* :class:`Prediction`, :class:`Answer`, :class:`Attempt` — what the loop's stages hand each
  other (the predictor's output, a certified answer, where a path stands);
* :class:`Timing`, :class:`Result` — what :meth:`~tmpc.control.loop.TransformerMPC.solve` returns.

The three records are never modified once built: a stage returns a new one. They are
not ``frozen`` only because a frozen dataclass costs up to ~0.8 µs more to build (8
fields), several times per call of a loop whose analytic path takes ~20 µs in all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError
from tmpc.qp.certificate import PROFILES, Certificate
from tmpc.qp.solution import Solution
from tmpc.solvers.base import solver_name

__all__ = [
    "LOOSE_ACTIVE",
    "PATHS",
    "WORKING_SET_THRESHOLD",
    "Answer",
    "Attempt",
    "BoolArray",
    "FloatArray",
    "PipelineConfig",
    "Prediction",
    "Result",
    "Timing",
]

#: A float vector (decision variables, duals, probabilities).
FloatArray = NDArray[np.float64]
#: A row mask of the original QP (``(m,)`` booleans) unless said otherwise.
BoolArray = NDArray[np.bool_]

#: How an answer was obtained: the first reduced solve, after repair rounds,
#: by the full QP, or by the analytic KKT path.
PATHS = ("reduced", "repaired", "full", "analytic", "exact")
#: Probability from which a row is *likely* active: the initial working set handed to the
#: backends that use one, and the set the analytic path solves as equalities. It is not the
#: predictor's threshold (which decides the kept rows, chosen on validation data for
#: coverage): kept rows only need to cover the active set, a working set guesses it.
WORKING_SET_THRESHOLD = 0.5
#: Slack (relative to 1 + |h_i|) under which a row of an *uncertified* answer (a full
#: one, or a reduced one repair cannot help) is taken into the working set when polishing it.
LOOSE_ACTIVE = 1e-4


@dataclass(slots=True)
class Prediction:
    """What the predictor said about one θ (step 1 of the loop).

    Attributes
    ----------
    probabilities:
        ``(m,)`` probability that each row of the original QP is active (Π^c).
    predicted:
        ``(m,)`` rows with probability >= the predictor's threshold: the reduced QP's rows.
    warm_x:
        ``(n,)`` predicted optimal decision vector (Π^w), or ``None``.
    """

    probabilities: FloatArray
    predicted: BoolArray
    warm_x: FloatArray | None

    @property
    def likely(self) -> BoolArray:
        """``(m,)`` rows with probability >= :data:`WORKING_SET_THRESHOLD` (a fresh array)."""
        return self.probabilities >= WORKING_SET_THRESHOLD


@dataclass(slots=True)
class Answer:
    """A candidate answer of the *original* QP with its certificate.

    Attributes
    ----------
    x:
        ``(n,)`` decision vector.
    y:
        ``(m,)`` inequality duals in the original row order (zero on removed rows).
    y_eq:
        ``(p,)`` equality duals, or ``None``.
    certificate:
        :func:`~tmpc.qp.certificate.certify` of ``(x, y, y_eq)`` for the original QP; an
        :class:`Answer` the loop returns always has ``certificate.optimal``.
    vertex:
        True when ``x`` solves the KKT system of its active set (a polished or analytic
        answer, or one of an exact active-set method): exact to rounding once its
        certificate holds at the ``exact`` profile.
    """

    x: FloatArray
    y: FloatArray
    y_eq: FloatArray | None
    certificate: Certificate
    vertex: bool = False

    @classmethod
    def of(
        cls, point: tuple[FloatArray, FloatArray, FloatArray | None, Certificate] | None
    ) -> Answer | None:
        """The record of a ``(z, y, y_eq, certificate)`` from :mod:`tmpc.qp.polish`, or ``None``."""
        return None if point is None else cls(*point, vertex=True)


@dataclass(slots=True)
class Attempt:
    """Where one path of the loop stands: its answer, if any, and what the :class:`Result` reports.

    Each stage takes an :class:`Attempt` and returns a new one; the loop turns the
    last into the :class:`Result` once ``answer`` is set (by the full QP at the latest).

    Attributes
    ----------
    path:
        The :data:`PATHS` entry this attempt would be reported as.
    kept:
        ``(m,)`` rows of the QP solved last (all rows for the full QP).
    rounds:
        Repair rounds performed so far.
    iterations:
        Backend iterations so far, summed over the solves.
    reduced_solve_time:
        Adapter seconds of the first reduced solve (the paper's t_RMPC), 0 without one.
    answer:
        The answer certified for the original QP, or ``None`` while there is none.
    solution:
        The backend's raw answer of the last reduced QP (``kept`` rows, reduced duals), if any.
    violated:
        ``(m,)`` original rows the last reduced answer violates, all of them removed ones:
        what a repair round adds back. ``None`` when repair cannot help (certified, no
        answer, or an answer that fails in another way).
    """

    path: str
    kept: BoolArray
    rounds: int = 0
    iterations: int = 0
    reduced_solve_time: float = 0.0
    answer: Answer | None = None
    solution: Solution | None = None
    violated: BoolArray | None = None

    def settled(self, answer: Answer | None, violated: BoolArray | None = None) -> Attempt:
        """This attempt with another ``answer`` and ``violated`` (the rest unchanged)."""
        return Attempt(
            self.path,
            self.kept,
            self.rounds,
            self.iterations,
            self.reduced_solve_time,
            answer,
            self.solution,
            violated,
        )

    def on_whole_qp(self, path: str, m: int, iterations: int, answer: Answer) -> Attempt:
        """The attempt after a solve of the whole QP (``m`` rows) that found ``answer``.

        Repair rounds, iterations and t_RMPC of this attempt stay counted;
        ``iterations`` are the whole solve's.
        """
        return Attempt(
            path,
            np.ones(m, dtype=bool),
            rounds=self.rounds,
            iterations=self.iterations + max(iterations, 0),
            reduced_solve_time=self.reduced_solve_time,
            answer=answer,
        )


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
        Pass rows with probability >= 0.5 as initial working set to the backends
        that use one (``adapter.uses_working_set``: DAQP, qpOASES, HiGHS).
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
        Unused, kept so that existing configs load: the analytic path solves any
        predicted set with the range-space kernel and caches nothing per set (it
        used to be the number of cached solution maps). Must be >= 0.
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
        object.__setattr__(self, "solver", solver_name(self.solver))  # "DAQP" → "daqp"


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
        The analytic path is one compiled call (the range-space kernel) that
        also evaluates ``q(θ), h(θ)``, certifies and repairs: its whole cost is
        counted here (``build`` and ``verify`` stay 0 when it is accepted). Every
        attempt adds to it: a kernel call that failed stays counted with the
        reduced solve after it.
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
        One of :data:`PATHS`: ``"reduced"`` (the predicted rows sufficed), ``"repaired"``
        (violated rows were added), ``"full"`` (the configured backend on the whole QP),
        ``"analytic"`` (the KKT solve of the predicted set, after the kernel's repair
        rounds if any), ``"exact"`` (tmpc's own exact path: the configured backend
        failed, or its answer had no exact vertex, so DAQP solved the whole QP).
    kept:
        ``(m,)`` rows of the last reduced QP (all rows for the full path; for the
        analytic path, the working set its answer was solved on).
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
