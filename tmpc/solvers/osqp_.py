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
C-level stdout silenced (``verbose`` is therefore not a setting).

Limits: ``max_iter`` and OSQP's own ``time_limit`` (seconds, which the common
``time_limit`` setting becomes), each for the first solve and for the
refinement; a solve they stop ends ``"max_iter"`` ("maximum iterations
reached", "run time limit reached"). The refinement is not started once
``time_limit`` is spent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, WarmStart
from tmpc.qp.twosided import TwoSidedForm
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map
from tmpc.solvers.limits import public_names
from tmpc.solvers.support import (
    bounds_as_rows,
    limits_form,
    pop_form,
    signed_multipliers,
    silenced,
    upper_csc,
)

#: OSQP's ``status_polish`` when no active row was found (nothing to polish).
POLISH_NOT_NEEDED = 2
_STATUS = status_map(
    optimal=("solved", "solved inaccurate"),
    infeasible=("primal infeasible", "primal infeasible inaccurate"),
    unbounded=("dual infeasible", "dual infeasible inaccurate"),
    max_iter=("maximum iterations reached", "run time limit reached"),
)


def _warm_start(solver: Any, qp: QP, form: TwoSidedForm, warm_start: WarmStart | None) -> bool:
    """Hand ``warm_start``'s ``x`` and ``y`` to ``solver``; True when there was either."""
    if warm_start is None or (warm_start.x is None and warm_start.y is None):
        return False
    y_start = None
    if warm_start.y is not None:  # OSQP's y: signed per constraint, then the equalities
        y_start = np.concatenate([signed_multipliers(form, warm_start.y), np.zeros(qp.p)])
    solver.warm_start(x=warm_start.x, y=y_start)
    return True


@register
class OsqpAdapter(
    SolverAdapter,
    name="osqp",
    in_extras=True,
    consumes=("x", "y"),
    default_settings={
        "form": "two_sided",
        # with polishing, 1e-5 certifies all 62 conformance problems (x to 1e-10
        # of DAQP's); 1e-7 gives the same answers with up to 10x the iterations
        "eps_abs": 1e-5,
        "eps_rel": 1e-5,
        "polishing": True,
        "polish_refine_iter": 10,
        "max_iter": 10_000,
        "refine_eps": 1e-8,
    },
    time_limit_option="time_limit",
):
    """OSQP with polishing, silent, on the two-sided form."""

    @classmethod
    def backend_options(cls) -> list[str]:
        """The fields of ``OSQPSettings`` and the names ``OSQP.update_settings`` maps."""
        import osqp

        fields = public_names(osqp.OSQP().ext.OSQPSettings)
        return [name for name in fields if name != "verbose"] + ["solver_type", "cg_preconditioner"]

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """OSQP on the rows and equalities; ADMM refined when there was nothing to polish."""
        import osqp

        layout, options = pop_form(settings, "two_sided")
        refine_eps = options.pop("refine_eps", None)
        with timer.setup:
            form = limits_form(qp, layout)  # crossed limits raise: answered "infeasible"
            form = bounds_as_rows(form, qp.n)  # OSQP has no separate bounds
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
                return RawAnswer.from_error(error)
            used = _warm_start(solver, qp, form, warm)
        with timer.solve, silenced():
            result = solver.solve(raise_error=False)
            iterations = int(result.info.iter)
            unpolished = result.info.status_polish == POLISH_NOT_NEEDED
            if refine_eps is not None and unpolished and not timer.expired():
                solver.update_settings(eps_abs=refine_eps, eps_rel=refine_eps)
                result = solver.solve(raise_error=False)  # continues from the iterate
                iterations += int(result.info.iter)
        raw = str(result.info.status)
        answer = RawAnswer(_STATUS.get(raw, STATUS_FAILED), raw, iterations, used)
        if answer.status == STATUS_OPTIMAL:
            answer.raw_status = f"{raw}; polish {result.info.status_polish}"
            # y: signed per constraint of the form (> 0 upper side binds), then the equalities
            y = np.asarray(result.y, dtype=float)
            answer.x = np.array(result.x, dtype=float)
            answer.y = form.row_duals(y[: form.n_general])
            answer.y_eq = y[form.n_general :].copy() if qp.p else None
        return answer
