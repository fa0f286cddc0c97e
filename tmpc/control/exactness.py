"""Every answer the loop returns is exact: the gate before the result, and the exact path.

An answer can certify at the loop's tolerance profile and still be ε-optimal
(an interior-point answer that polishing could not turn into a vertex, a
backend that stopped short). The gate keeps an answer only when it is a
vertex (:attr:`Answer.vertex`, or an exact active-set backend's) whose
residuals hold at the ``exact`` profile; otherwise it looks for the vertex
behind it (:func:`tmpc.qp.polish.exact_vertex`) and, failing that, takes the
exact path: DAQP, an exact active-set method and a dependency of tmpc, solves
the whole QP (``Result.path == "exact"``). The same path answers when the
configured backend fails on a feasible instance. An infeasible or unbounded
QP raises :class:`~tmpc.errors.InfeasibleProblemError` or
:class:`~tmpc.errors.UnboundedProblemError`; with no exact answer at all the
error names the backend's failure.
"""

from __future__ import annotations

import dataclasses
import time

from tmpc.control.types import Answer, Attempt, Timing
from tmpc.errors import SolverFailedError
from tmpc.qp.certificate import Tolerances, certify
from tmpc.qp.polish import CholeskyKKT, exact_vertex
from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_INFEASIBLE, STATUS_UNBOUNDED, Solution
from tmpc.solvers import EXACT_FALLBACK, raise_for_status
from tmpc.solvers import solve as solve_qp

__all__ = ["ExactGate"]


class ExactGate:
    """The last check of the loop: an exact answer, or the exact path.

    Parameters
    ----------
    backend_exact:
        The configured backend's ``adapter.exact_vertex``.
    tolerances:
        The loop's certification profile (the returned certificates are at it).
    kkt:
        A Cholesky factor of ``P`` for the vertex search, or ``None``.
    """

    def __init__(self, backend_exact: bool, tolerances: Tolerances, kkt: CholeskyKKT | None):
        self.backend_exact = backend_exact
        self.tolerances = tolerances
        self.kkt = kkt

    def is_exact(self, answer: Answer) -> bool:
        """True when ``answer`` is a vertex that holds at the ``exact`` profile."""
        return (answer.vertex or self.backend_exact) and answer.certificate.exact

    def check(self, qp: QP, attempt: Attempt, timing: Timing) -> Attempt:
        """``attempt`` when its answer is exact; else the vertex behind it, or the exact path."""
        answer = attempt.answer
        assert answer is not None
        if self.is_exact(answer):
            return attempt
        start = time.perf_counter()
        found = exact_vertex(qp, answer.x, answer.y, kkt=self.kkt)
        timing.polish += time.perf_counter() - start
        if found is not None:
            z, y, y_eq, _ = found
            certificate = certify(qp, z, y, self.tolerances, y_eq=y_eq)
            return dataclasses.replace(attempt, answer=Answer(z, y, y_eq, certificate, True))
        return self.exact_path(qp, attempt, timing, "its answer had no exact vertex")

    def exact_path(self, qp: QP, attempt: Attempt, timing: Timing, failure: str) -> Attempt:
        """DAQP on the whole QP, after the backend's ``failure``; raises when it cannot answer."""
        start = time.perf_counter()
        solution = solve_qp(qp, EXACT_FALLBACK, tolerances=self.tolerances, check=False)
        timing.full += time.perf_counter() - start
        if not solution.optimal or solution.x is None or solution.y is None:
            _raise(qp, solution, failure)
        assert solution.x is not None and solution.y is not None
        assert solution.certificate is not None
        answer = Answer(solution.x, solution.y, solution.y_eq, solution.certificate, True)
        return attempt.on_whole_qp("exact", qp.m, solution.iterations, answer)


def _raise(qp: QP, solution: Solution, failure: str) -> None:
    """The error of a QP the exact path could not answer either."""
    if solution.status in (STATUS_INFEASIBLE, STATUS_UNBOUNDED):
        raise_for_status(solution, qp)  # InfeasibleProblemError / UnboundedProblemError
    raise SolverFailedError(
        f"no exact answer: the configured backend failed ({failure}) and {EXACT_FALLBACK}, "
        f"tmpc's exact path, did not certify the full QP either (status {solution.status!r}, "
        f"{solution.raw_status!r}); check θ, or report the QP (qp.P, q, G, h) to tmpc"
    )
