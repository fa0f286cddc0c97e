"""Steps 2–5 of the execution loop: the reduced QP solved, verified on every row, repaired.

:class:`ReducedPath` solves the QP of the predicted rows with the backend,
certifies its answer against the **original** QP (reduced duals extended by
zeros on the removed rows), adds back removed rows the answer violates and
re-solves, and finally polishes (or rescues) the answer. It hands back an
:class:`~tmpc.control.types.Attempt`; one without an answer goes to the full QP
(:class:`tmpc.control.loop.TransformerMPC`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from tmpc.control.polishing import Polisher
from tmpc.control.types import (
    Answer,
    Attempt,
    BoolArray,
    FloatArray,
    PipelineConfig,
    Prediction,
    Timing,
)
from tmpc.qp.certificate import Tolerances, certify
from tmpc.qp.program import QP
from tmpc.qp.solution import Solution, WarmStart
from tmpc.solvers.base import SolverAdapter

__all__ = ["ReducedPath", "certificate_active", "expand", "primal_start"]


class ReducedPath:
    """Reduce → solve → verify → repair with one backend (see the module docstring).

    Parameters
    ----------
    adapter:
        The backend; its ``uses_primal_start`` / ``uses_working_set`` decide which
        starts it is given.
    config:
        The loop's settings (``use_warm_start``, ``use_working_set``, ``max_repair_rounds``).
    settings:
        Backend settings (the adapter's defaults updated by the config).
    tolerances:
        The certification profile.
    polisher:
        Polishes the final answer (or rescues an uncertified one).
    """

    def __init__(
        self,
        adapter: SolverAdapter,
        config: PipelineConfig,
        settings: dict[str, Any],
        tolerances: Tolerances,
        polisher: Polisher,
    ) -> None:
        self.adapter = adapter
        self.config = config
        self.settings = settings
        self.tolerances = tolerances
        self.polisher = polisher

    def solve(self, qp: QP, prediction: Prediction, timing: Timing) -> Attempt:
        """Steps 2–4: the QP of the predicted rows, solved once and verified on every row."""
        start = time.perf_counter()
        kept = prediction.predicted.copy()
        solution = self.solve_rows(qp, kept, prediction.likely, prediction.warm_x)
        timing.solve += time.perf_counter() - start
        first = Attempt(
            "reduced",
            kept,
            iterations=max(solution.iterations, 0),
            reduced_solve_time=solution.total_time,
            solution=solution,
        )
        start = time.perf_counter()
        attempt = self.verify(qp, first)
        timing.verify += time.perf_counter() - start
        return attempt

    def repair(self, qp: QP, attempt: Attempt, timing: Timing) -> Attempt:
        """Step 5: add the violated rows back and re-solve, at most ``max_repair_rounds`` times."""
        start = time.perf_counter()
        while (
            attempt.answer is None
            and attempt.violated is not None
            and attempt.rounds < self.config.max_repair_rounds
        ):
            attempt = self._repair_round(qp, attempt)
        timing.repair = time.perf_counter() - start
        return attempt

    def _repair_round(self, qp: QP, attempt: Attempt) -> Attempt:
        """One repair round: the kept rows plus the violated ones, solved and verified."""
        assert attempt.solution is not None and attempt.solution.x is not None
        assert attempt.violated is not None
        previous = attempt.solution.x
        # Invariant: the violated rows are all removed ones (see verify), so kept grows
        # strictly: each round's QP is a tighter relaxation, the full QP at worst.
        kept = attempt.kept | attempt.violated
        # Working-set guess: the violated rows, and the kept rows tight at the last answer.
        guess = attempt.violated | (certificate_active(qp, previous, self.tolerances) & kept)
        solution = self.solve_rows(qp, kept, guess, previous)
        enlarged = Attempt(
            "repaired",
            kept,
            rounds=attempt.rounds + 1,
            iterations=attempt.iterations + max(solution.iterations, 0),
            reduced_solve_time=attempt.reduced_solve_time,
            solution=solution,
        )
        return self.verify(qp, enlarged)

    def solve_rows(
        self, qp: QP, kept: BoolArray, likely: BoolArray, warm_x: FloatArray | None
    ) -> Solution:
        """The QP of the rows ``kept``, started from ``warm_x`` and the working set ``likely``.

        Each start goes only to a backend that uses it, and only when the config allows.
        """
        # Rows are one-sided: the two sides of a two-sided limit are kept or removed on their
        # own (select_rows unlinks a pair missing a side); two-sided adapters re-merge pairs.
        reduced = qp.select_rows(kept)
        warm = None
        x = primal_start(self.config, self.adapter, warm_x)
        use_set = self.config.use_working_set and self.adapter.uses_working_set
        if x is not None or use_set:
            # In the reduced QP's row order: the guess restricted to the kept rows.
            warm = WarmStart(x=x, active=likely[kept] if use_set else None)
        return self.adapter.solve(reduced, warm, self.settings)

    def verify(self, qp: QP, attempt: Attempt) -> Attempt:
        """Step 4: ``attempt`` with its answer when certified for the original QP, else with
        the rows to add back (``violated``), or neither when repair cannot help.

        ``attempt`` has neither yet. ``violated`` stays ``None`` for no answer, or for
        an answer that fails in another way (an inexact backend: it may still be rescued).
        """
        solution = attempt.solution
        assert solution is not None
        if solution.status != "optimal" or solution.x is None or solution.y is None:
            return attempt
        # Zero duals on the removed rows: the reduced answer is certified on every original row.
        y = expand(solution.y, attempt.kept, qp.m)
        try:
            certificate = certify(qp, solution.x, y, self.tolerances, y_eq=solution.y_eq)
        except ValueError:  # NaN in a backend's answer
            return attempt
        if certificate.optimal:
            return attempt.settled(Answer(solution.x, y, solution.y_eq, certificate))
        violated = certificate.slack < -certificate.bounds["primal"]
        # Repair helps only when every violated row is a removed one: a violated kept row
        # means the backend's answer is wrong, not the reduction.
        if violated.any() and not (violated & attempt.kept).any():
            return attempt.settled(None, violated)
        return attempt

    def finish(self, qp: QP, attempt: Attempt, timing: Timing) -> Attempt:
        """The answer polished; without one, an answer repair cannot help rescued by polishing."""
        if attempt.answer is not None:
            polished = self.polisher.polished(qp, attempt.answer, timing)
            return attempt if polished is attempt.answer else attempt.settled(polished)
        solution = attempt.solution
        if attempt.violated is not None or solution is None:  # repair ran out: the full QP
            return attempt
        if solution.x is None or solution.y is None:
            return attempt
        y = expand(solution.y, attempt.kept, qp.m)
        return attempt.settled(self.polisher.rescued(qp, solution.x, y, timing))


def primal_start(
    config: PipelineConfig, adapter: SolverAdapter, warm_x: FloatArray | None
) -> FloatArray | None:
    """``warm_x`` when the config and the backend use a primal start, else ``None``."""
    if config.use_warm_start and adapter.uses_primal_start:
        return warm_x
    return None


def certificate_active(qp: QP, x: FloatArray, tolerances: Tolerances) -> BoolArray:
    """Rows of ``qp`` that hold with equality (within tolerance) at ``x``."""
    return qp.h - qp.G @ x <= tolerances.active


def expand(values: FloatArray | None, kept: BoolArray, m: int) -> FloatArray:
    """``values`` of the kept rows scattered into ``(m,)``, zeros on the removed rows."""
    full = np.zeros(m)
    if values is not None:
        full[kept] = values
    return full
