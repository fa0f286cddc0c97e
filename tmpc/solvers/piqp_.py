r"""PIQP (proximal interior point), called directly through ``piqp.DenseSolver``.

PIQP solves ``min ½xᵀPx + cᵀx`` s.t. ``A x = b``, ``h_l <= G x <= h_u``,
``x_l <= x <= x_u`` natively, so tmpc's rows go in the two-sided form
(:func:`tmpc.qp.twosided.to_two_sided`); ``form="one_sided"`` passes
``G z <= h`` with ``h_l = -inf`` instead (for comparisons). Measured over
qpbenchmark's MPC problems (setup + solve, one thread), the two-sided form is
faster: WHLIPBAL 0.16 against 0.33 ms, QUADCMPC 50 against 59 ms (dense
backend), LIPMWALK about equal. The ``backend`` setting (``"auto"``,
``"dense"``, ``"sparse"``) picks ``DenseSolver`` or ``SparseSolver``; ``auto``
follows :func:`tmpc.solvers.support.use_sparse` (sparse for large, sparse
QPs: 14x faster on QUADCMPC).

Duals: PIQP's stationarity is
``Px + c + Aᵀy + Gᵀ(z_u - z_l) + (z_bu - z_bl) = 0`` with every ``z >= 0``,
so ``z_u - z_l`` and ``z_bu - z_bl`` are the signed multipliers of the
two-sided form (positive when the upper side binds) and ``y`` is ``y_eq``.

Warm start (checked with piqp 0.7.0): ``DenseSolver.solve()`` takes no
starting point and the Python API exposes none, so nothing is consumed;
qpsolvers likewise drops ``initvals`` for PIQP.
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
    crossed_solution,
    diagnosed,
    one_sided_form,
    pop_form,
    upper_csc,
    use_sparse,
)


def _status_map(piqp: Any) -> dict[Any, str]:
    return {
        piqp.PIQP_SOLVED: STATUS_OPTIMAL,
        piqp.PIQP_PRIMAL_INFEASIBLE: STATUS_INFEASIBLE,
        piqp.PIQP_DUAL_INFEASIBLE: STATUS_UNBOUNDED,
        piqp.PIQP_MAX_ITER_REACHED: STATUS_MAX_ITER,
    }


@register
class PiqpAdapter(SolverAdapter):
    """PIQP's dense or sparse solver on the two-sided form, silent."""

    name = "piqp"
    module = "piqp"
    install_hint = "pip install piqp"
    # PIQP's defaults (eps_abs 1e-8, eps_rel 1e-9, duality-gap check on)
    # certify at the default profile; spelled out to be explicit.
    default_settings: ClassVar[dict[str, Any]] = {
        "form": "two_sided",
        "backend": "auto",
        "eps_abs": 1e-8,
        "eps_rel": 1e-9,
        "max_iter": 250,
    }

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        """Solve ``qp``; a failure is diagnosed (infeasible / unbounded) by two LPs."""
        return diagnosed(self._solve(qp, warm_start, settings), qp)

    def _solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import piqp

        layout, options = pop_form(settings, "two_sided")
        sparse = use_sparse(qp, options.pop("backend", "auto"))
        start = time.perf_counter()
        form = to_two_sided(qp) if layout == "two_sided" else one_sided_form(qp)
        crossed = crossed_solution(self.name, form, time.perf_counter() - start)
        if crossed is not None:
            return crossed
        solver = piqp.SparseSolver() if sparse else piqp.DenseSolver()
        solver.settings.verbose = False
        solver.settings.compute_timings = False
        for key, value in options.items():
            setattr(solver.settings, key, value)
        matrix = sp.csc_matrix if sparse else np.asfortranarray
        bounds: dict[str, Any] = {}
        if form.n_bounds:
            bounds = {"x_l": form.lb, "x_u": form.ub}
        general: dict[str, Any] = {}
        if form.n_general:
            general = {"G": matrix(form.C), "h_l": form.l, "h_u": form.u}
        equality: dict[str, Any] = {}
        if qp.A is not None:
            equality = {"A": matrix(qp.A), "b": qp.b}
        hessian = upper_csc(qp.P) if sparse else np.asfortranarray(qp.P)
        try:
            solver.setup(hessian, qp.q, **equality, **general, **bounds)
        except (ValueError, RuntimeError) as error:
            return self._failed(error, time.perf_counter() - start, 0.0)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        try:
            raw = solver.solve()
        except (ValueError, RuntimeError) as error:
            return self._failed(error, setup_time, time.perf_counter() - start)
        solve_time = time.perf_counter() - start
        result = solver.result
        status = _status_map(piqp).get(raw, STATUS_FAILED)
        iterations = int(result.info.iter)
        if status != STATUS_OPTIMAL:
            return Solution(
                None, None, None, status, self.name, iterations, setup_time, solve_time,
                raw_status=str(raw),
            )  # fmt: skip
        parts = []
        if form.n_bounds:
            parts.append(np.asarray(result.z_bu) - np.asarray(result.z_bl))
        if form.n_general:
            parts.append(np.asarray(result.z_u) - np.asarray(result.z_l))
        signed = np.concatenate(parts) if parts else np.zeros(0)
        return Solution(
            x=np.array(result.x, dtype=float),
            y=form.row_duals(signed),
            y_eq=np.array(result.y, dtype=float) if qp.p else None,
            status=status,
            solver=self.name,
            iterations=iterations,
            setup_time=setup_time,
            solve_time=solve_time,
            raw_status=str(raw),
        )

    def _failed(self, error: Exception, setup_time: float, solve_time: float) -> Solution:
        return Solution(
            None, None, None, STATUS_FAILED, self.name, -1, setup_time, solve_time,
            raw_status=f"{type(error).__name__}: {error}",
        )  # fmt: skip
