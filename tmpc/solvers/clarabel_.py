r"""Clarabel (conic interior point), called directly (an extra solver).

Clarabel solves ``min ½xᵀPx + qᵀx`` s.t. ``A x + s = b``, ``s ∈ K`` with
``P``'s upper triangle in CSC. A QP needs two cones: the zero cone for the
equality rows (``s = 0``) and the non-negative orthant for ``G z <= h``.
Clarabel has no interval or box cone, so a two-sided limit stays two rows:
tmpc's one-sided rows are exactly its native form (no ``form`` setting).

Duals: ``Px + q + Aᵀz = 0`` with ``z`` in the dual cone — ``z >= 0`` on the
orthant rows, free on the zero cone — so the orthant part of ``z`` is tmpc's
``y`` and the zero-cone part ``y_eq``, unchanged.

Warm start (checked with clarabel 0.11.1): ``DefaultSolver`` takes no
starting point (interior-point start from its own initialisation), so
nothing is consumed; qpsolvers drops ``initvals`` for Clarabel too.
``AlmostSolved`` (reduced tolerances) counts as optimal and is left to
certification.

Limits: ``max_iter`` and Clarabel's own ``time_limit`` (seconds, which the common
``time_limit`` setting becomes); a solve they stop ends ``"max_iter"``
(``MaxIterations``, ``MaxTime``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, WarmStart
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map
from tmpc.solvers.limits import public_names
from tmpc.solvers.support import upper_csc

_STATUS = status_map(
    optimal=("Solved", "AlmostSolved"),
    infeasible=("PrimalInfeasible", "AlmostPrimalInfeasible"),
    unbounded=("DualInfeasible", "AlmostDualInfeasible"),
    max_iter=("MaxIterations", "MaxTime"),
)


def _cone_data(clarabel: Any, qp: QP) -> tuple[sp.csc_matrix, np.ndarray, list[Any]]:
    """``(A, b, cones)``: the equality rows in a zero cone, then ``G z <= h`` in an orthant."""
    blocks, rhs, cones = [], [], []
    if qp.A is not None:
        assert qp.b is not None
        blocks.append(qp.A)
        rhs.append(qp.b)
        cones.append(clarabel.ZeroConeT(qp.p))
    if qp.m:
        blocks.append(qp.G)
        rhs.append(qp.h)
        cones.append(clarabel.NonnegativeConeT(qp.m))
    A = sp.csc_matrix(np.vstack(blocks)) if blocks else sp.csc_matrix((0, qp.n))
    return A, np.concatenate(rhs) if rhs else np.zeros(0), cones


@register
class ClarabelAdapter(
    SolverAdapter,
    name="clarabel",
    in_extras=True,
    # Clarabel's defaults (tol_gap_abs = tol_gap_rel = tol_feas = 1e-8)
    # certify at the default profile; spelled out to be explicit.
    default_settings={"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8, "max_iter": 200},
    time_limit_option="time_limit",
):
    """Clarabel with a zero cone (equalities) and an orthant (``G z <= h``), silent."""

    @classmethod
    def backend_options(cls) -> list[str]:
        """The fields of Clarabel's ``DefaultSettings``."""
        import clarabel

        return [name for name in public_names(clarabel.DefaultSettings()) if name != "default"]

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """Clarabel's ``DefaultSolver`` on the cone data; its ``z`` holds both duals."""
        import clarabel

        with timer.setup:
            A, b, cones = _cone_data(clarabel, qp)
            options = clarabel.DefaultSettings()
            options.verbose = False
            for key, value in settings.items():
                setattr(options, key, value)
            try:
                solver = clarabel.DefaultSolver(upper_csc(qp.P), qp.q, A, b, cones, options)
            except (ValueError, RuntimeError, TypeError) as error:
                return RawAnswer.from_error(error)
        with timer.solve:
            result = solver.solve()
        raw = str(result.status)
        answer = RawAnswer(_STATUS.get(raw, STATUS_FAILED), raw, int(result.iterations))
        if answer.status == STATUS_OPTIMAL:
            # z: the zero-cone part (free) is y_eq, the orthant part (>= 0) is y, unchanged
            z = np.asarray(result.z, dtype=float)
            answer.x = np.array(result.x, dtype=float)
            answer.y = z[qp.p :].copy()
            answer.y_eq = z[: qp.p].copy() if qp.p else None
        return answer
