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
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_OPTIMAL,
    STATUS_UNBOUNDED,
    Solution,
    WarmStart,
)
from tmpc.solvers.base import SolverAdapter, register
from tmpc.solvers.support import diagnosed, upper_csc

_STATUS = {
    "Solved": STATUS_OPTIMAL,
    "AlmostSolved": STATUS_OPTIMAL,
    "PrimalInfeasible": STATUS_INFEASIBLE,
    "AlmostPrimalInfeasible": STATUS_INFEASIBLE,
    "DualInfeasible": STATUS_UNBOUNDED,
    "AlmostDualInfeasible": STATUS_UNBOUNDED,
    "MaxIterations": STATUS_MAX_ITER,
    "MaxTime": STATUS_MAX_ITER,
}


@register
class ClarabelAdapter(SolverAdapter):
    """Clarabel with a zero cone (equalities) and an orthant (``G z <= h``), silent."""

    name = "clarabel"
    module = "clarabel"
    install_hint = "pip install clarabel (or pip install 'tmpc[extras]')"
    # Clarabel's defaults (tol_gap_abs = tol_gap_rel = tol_feas = 1e-8)
    # certify at the default profile; spelled out to be explicit.
    default_settings: ClassVar[dict[str, Any]] = {
        "tol_gap_abs": 1e-8,
        "tol_gap_rel": 1e-8,
        "tol_feas": 1e-8,
        "max_iter": 200,
    }

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        """Solve ``qp``; a failure is diagnosed (infeasible / unbounded) by two LPs."""
        return diagnosed(self._solve(qp, warm_start, settings), qp)

    def _solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import clarabel

        start = time.perf_counter()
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
        b = np.concatenate(rhs) if rhs else np.zeros(0)
        options = clarabel.DefaultSettings()
        options.verbose = False
        for key, value in settings.items():
            setattr(options, key, value)
        try:
            solver = clarabel.DefaultSolver(upper_csc(qp.P), qp.q, A, b, cones, options)
        except (ValueError, RuntimeError, TypeError) as error:
            return Solution(
                None, None, None, STATUS_FAILED, self.name, -1, time.perf_counter() - start,
                raw_status=f"{type(error).__name__}: {error}",
            )  # fmt: skip
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        result = solver.solve()
        solve_time = time.perf_counter() - start
        raw = str(result.status)
        status = _STATUS.get(raw, STATUS_FAILED)
        iterations = int(result.iterations)
        if status != STATUS_OPTIMAL:
            return Solution(
                None, None, None, status, self.name, iterations, setup_time, solve_time,
                raw_status=raw,
            )  # fmt: skip
        z = np.asarray(result.z, dtype=float)
        return Solution(
            x=np.array(result.x, dtype=float),
            y=z[qp.p :].copy(),
            y_eq=z[: qp.p].copy() if qp.p else None,
            status=status,
            solver=self.name,
            iterations=iterations,
            setup_time=setup_time,
            solve_time=solve_time,
            raw_status=raw,
        )
