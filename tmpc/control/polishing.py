"""Polishing the loop's answers into the exact KKT point of their active set.

Answers of backends that are not exact active-set methods (``adapter.exact_vertex``
false: interior-point, ADMM, HiGHS) are ε-optimal: certified residuals of 1e-6
can leave |z − z*| ≈ 1e-3 on ill-conditioned MPC Hessians. :class:`Polisher`
turns them into the exact solution on their active set (a KKT solve,
:func:`tmpc.qp.polish.polish_working_set`), kept only when that certifies too,
and rescues answers that narrowly fail certification the same way.
"""

from __future__ import annotations

import time

import numpy as np

from tmpc.control.types import LOOSE_ACTIVE, Answer, BoolArray, FloatArray, Timing
from tmpc.qp.certificate import PROFILES, Tolerances
from tmpc.qp.polish import CholeskyKKT, polish_working_set
from tmpc.qp.program import QP

__all__ = ["Polisher"]


class Polisher:
    """Exact KKT points from the loop's answers (``PipelineConfig.polish``).

    Parameters
    ----------
    enabled:
        ``PipelineConfig.polish``: without it every method returns its answer as it is
        (and :meth:`rescued` returns ``None``).
    exact_vertex:
        The backend's ``adapter.exact_vertex``: its optimal answers are never polished
        by :meth:`polished`.
    tolerances:
        The certification profile; rows with duals above ``tolerances.strong`` join the
        working set.
    kkt:
        A Cholesky factor of ``P`` (:class:`~tmpc.qp.polish.CholeskyKKT`), or ``None`` to
        solve each KKT system by least squares.
    """

    def __init__(
        self, enabled: bool, exact_vertex: bool, tolerances: Tolerances, kkt: CholeskyKKT | None
    ) -> None:
        self.enabled = enabled
        self.exact_vertex = exact_vertex
        self.tolerances = tolerances
        self.kkt = kkt

    def polished(self, qp: QP, answer: Answer, timing: Timing) -> Answer:
        """The exact KKT point on the answer's active set, when polishing applies and certifies."""
        if not self.enabled or self.exact_vertex:
            return answer
        return self.polish(qp, answer, timing)

    def polish(self, qp: QP, answer: Answer, timing: Timing) -> Answer:
        """The exact KKT point on the answer's active set if it certifies, else the answer.

        Unlike :meth:`polished` this ignores ``exact_vertex`` (for the answers of a
        persistent workspace that is not exact, e.g. qpOASES' hot start).
        """
        if not self.enabled:
            return answer
        start = time.perf_counter()
        working = answer.certificate.active | (answer.y > self.tolerances.strong)
        return self._on(qp, working, timing, start) or answer

    def rescued(self, qp: QP, x: FloatArray, y: FloatArray, timing: Timing) -> Answer | None:
        """A narrowly uncertified answer ``(x, y)`` polished on its loosely detected active set.

        ``None`` when polishing is off or the polished point does not certify either.
        """
        if not self.enabled:
            return None
        start = time.perf_counter()
        # Looser than the certificate's active test: an uncertified answer's tight rows
        # may sit a little off their limit.
        working = (qp.h - qp.G @ x <= LOOSE_ACTIVE * (1.0 + np.abs(qp.h))) | (
            y > self.tolerances.strong
        )
        return self._on(qp, working, timing, start)

    def _on(self, qp: QP, working: BoolArray, timing: Timing, start: float) -> Answer | None:
        """The certified KKT point from the working set ``working``; polish time since ``start``."""
        # certified at the exact profile: a polished answer is the vertex, not a point near it
        polished = polish_working_set(qp, working, PROFILES["exact"], kkt=self.kkt)
        timing.polish += time.perf_counter() - start
        return Answer.of(polished)
