r"""OSQP (ADMM), called directly through ``osqp.OSQP`` (an extra solver).

OSQP solves ``min ½xᵀPx + qᵀx`` s.t. ``l <= A x <= u`` with ``P``'s upper
triangle in CSC. tmpc passes the two-sided form
(:func:`tmpc.qp.twosided.to_two_sided`, simple bounds as identity rows
since OSQP has no separate bounds) followed by the equality rows with
``l = u = b``; ``form="one_sided"`` passes ``G z <= h`` with ``l = -inf``
(measured setup + solve on one thread: about as fast on LIPMWALK and WHLIPBAL,
13.8 against 10.2 ms on QUADCMPC, and it wrongly reports LIPMWALK4 primal
infeasible).

Duals: ``Px + q + Aᵀy = 0`` with ``y_i > 0`` when the upper limit binds — the
signed convention of the two-sided form; the equality rows' ``y`` is
``y_eq``.

Warm start (checked with osqp 1.1.3): ``OSQP.warm_start(x=, y=)`` is consumed
(from the exact ``(x, y)`` of WHLIPBAL0 it stops at the first convergence
check, 25 iterations, against 175 cold; ``x`` alone gives 125).
``uses_primal_start`` and ``uses_dual_start`` are true.

Accuracy: ADMM alone reaches ``eps`` slowly; solution polishing (on by
default here) solves the KKT system of the detected active set and is what
certifies at the default profile. When OSQP finds no active row there is
nothing to polish ("Polishing not needed", e.g. an unconstrained or reduced
QP) and the ``eps = 1e-5`` iterate is not accurate enough; the adapter then
continues ADMM from that iterate to ``refine_eps`` (tmpc-level setting,
``1e-8``; ``None`` disables), 25 more iterations on WHLIPBAL10. OSQP prints
"Polishing not needed" whatever ``verbose`` says; the call runs with the
C-level stdout silenced.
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
from tmpc.qp.twosided import to_two_sided
from tmpc.solvers.base import SolverAdapter, register
from tmpc.solvers.support import (
    bounds_as_rows,
    crossed_solution,
    diagnosed,
    one_sided_form,
    pop_form,
    signed_multipliers,
    silenced,
    upper_csc,
)

#: OSQP's ``status_polish`` when no active row was found (nothing to polish).
POLISH_NOT_NEEDED = 2
_STATUS = {
    "solved": STATUS_OPTIMAL,
    "solved inaccurate": STATUS_OPTIMAL,
    "primal infeasible": STATUS_INFEASIBLE,
    "primal infeasible inaccurate": STATUS_INFEASIBLE,
    "dual infeasible": STATUS_UNBOUNDED,
    "dual infeasible inaccurate": STATUS_UNBOUNDED,
    "maximum iterations reached": STATUS_MAX_ITER,
    "run time limit reached": STATUS_MAX_ITER,
}


@register
class OsqpAdapter(SolverAdapter):
    """OSQP with polishing, silent, on the two-sided form."""

    name = "osqp"
    module = "osqp"
    install_hint = "pip install osqp (or pip install 'tmpc[extras]')"
    uses_primal_start = True
    uses_dual_start = True
    default_settings: ClassVar[dict[str, Any]] = {
        "form": "two_sided",
        # with polishing, 1e-5 certifies all 62 conformance problems (x to 1e-10
        # of DAQP's); 1e-7 gives the same answers with up to 10x the iterations
        "eps_abs": 1e-5,
        "eps_rel": 1e-5,
        "polishing": True,
        "polish_refine_iter": 10,
        "max_iter": 10_000,
        "refine_eps": 1e-8,
    }

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        """Solve ``qp``; a failure is diagnosed (infeasible / unbounded) by two LPs."""
        return diagnosed(self._solve(qp, warm_start, settings), qp)

    def _solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import osqp

        layout, options = pop_form(settings, "two_sided")
        refine_eps = options.pop("refine_eps", None)
        start = time.perf_counter()
        form = bounds_as_rows(
            to_two_sided(qp) if layout == "two_sided" else one_sided_form(qp), qp.n
        )
        crossed = crossed_solution(self.name, form, time.perf_counter() - start)
        if crossed is not None:
            return crossed
        rows, lower, upper = form.C, form.l, form.u
        if qp.A is not None:
            rows = np.vstack([rows, qp.A])
            lower = np.concatenate([lower, qp.b])
            upper = np.concatenate([upper, qp.b])
        solver = osqp.OSQP()
        try:
            with silenced():
                solver.setup(
                    upper_csc(qp.P), qp.q, sp.csc_matrix(rows), lower, upper,
                    verbose=False, **options,
                )  # fmt: skip
        except (ValueError, osqp.OSQPException) as error:
            return self._failed(f"{type(error).__name__}: {error}", time.perf_counter() - start)
        used = warm_start is not None and (warm_start.x is not None or warm_start.y is not None)
        if used:
            assert warm_start is not None
            y_start = None
            if warm_start.y is not None:
                y_start = np.concatenate([signed_multipliers(form, warm_start.y), np.zeros(qp.p)])
            solver.warm_start(x=warm_start.x, y=y_start)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        with silenced():
            result = solver.solve(raise_error=False)
            iterations = int(result.info.iter)
            if refine_eps is not None and result.info.status_polish == POLISH_NOT_NEEDED:
                solver.update_settings(eps_abs=refine_eps, eps_rel=refine_eps)
                result = solver.solve(raise_error=False)  # continues from the iterate
                iterations += int(result.info.iter)
        solve_time = time.perf_counter() - start
        raw = str(result.info.status)
        status = _STATUS.get(raw, STATUS_FAILED)
        if status != STATUS_OPTIMAL:
            return Solution(
                None, None, None, status, self.name, iterations, setup_time, solve_time, used, raw
            )
        y = np.asarray(result.y, dtype=float)
        return Solution(
            x=np.array(result.x, dtype=float),
            y=form.row_duals(y[: form.n_general]),
            y_eq=y[form.n_general :].copy() if qp.p else None,
            status=status,
            solver=self.name,
            iterations=iterations,
            setup_time=setup_time,
            solve_time=solve_time,
            warm_start_used=used,
            raw_status=f"{raw}; polish {result.info.status_polish}",
        )

    def _failed(self, raw: str, setup_time: float) -> Solution:
        return Solution(None, None, None, STATUS_FAILED, self.name, -1, setup_time, raw_status=raw)
