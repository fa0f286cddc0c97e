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

Limits: PIQP 0.7 has no wall-time limit; ``max_iter`` (interior-point
iterations, each one factorisation) alone bounds a call, and the ``time_limit``
setting is accepted but has nothing to stop.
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
from tmpc.solvers.support import limits_form, pop_form, upper_csc, use_sparse


def _status_map(piqp: Any) -> dict[Any, str]:
    """PIQP's statuses as tmpc statuses."""
    return status_map(
        optimal=(piqp.PIQP_SOLVED,),
        infeasible=(piqp.PIQP_PRIMAL_INFEASIBLE,),
        unbounded=(piqp.PIQP_DUAL_INFEASIBLE,),
        max_iter=(piqp.PIQP_MAX_ITER_REACHED,),
    )


def _data(qp: QP, form: TwoSidedForm, sparse: bool) -> dict[str, Any]:
    """Keyword arguments of ``solver.setup``: ``qp`` in ``form`` (equalities, rows, bounds)."""
    matrix = sp.csc_matrix if sparse else np.asfortranarray
    data: dict[str, Any] = {"P": upper_csc(qp.P) if sparse else np.asfortranarray(qp.P), "c": qp.q}
    if qp.A is not None:
        data.update(A=matrix(qp.A), b=qp.b)
    if form.n_general:
        data.update(G=matrix(form.C), h_l=form.l, h_u=form.u)
    if form.n_bounds:
        data.update(x_l=form.lb, x_u=form.ub)
    return data


@register
class PiqpAdapter(
    SolverAdapter,
    name="piqp",
    # PIQP's defaults (eps_abs 1e-8, eps_rel 1e-9, duality-gap check on)
    # certify at the default profile; spelled out to be explicit.
    default_settings={
        "form": "two_sided",
        "backend": "auto",
        "eps_abs": 1e-8,
        "eps_rel": 1e-9,
        "max_iter": 250,
    },
):
    """PIQP's dense or sparse solver on the two-sided form, silent."""

    @classmethod
    def backend_options(cls) -> list[str]:
        """The fields of PIQP's settings (the same for both solvers)."""
        import piqp

        return public_names(piqp.DenseSolver().settings)

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """PIQP's dense or sparse solver on the rows in the ``form`` setting."""
        import piqp

        layout, options = pop_form(settings, "two_sided")
        sparse = use_sparse(qp, options.pop("backend", "auto"))
        with timer.setup:
            form = limits_form(qp, layout)  # crossed limits raise: answered "infeasible"
            solver = piqp.SparseSolver() if sparse else piqp.DenseSolver()
            solver.settings.verbose = False
            solver.settings.compute_timings = False
            for key, value in options.items():
                setattr(solver.settings, key, value)
            data = _data(qp, form, sparse)
            try:
                solver.setup(**data)
            except (ValueError, RuntimeError) as error:
                return RawAnswer.from_error(error)
        with timer.solve:
            try:
                code = solver.solve()
            except (ValueError, RuntimeError) as error:
                return RawAnswer.from_error(error)
        result = solver.result
        status = _status_map(piqp).get(code, STATUS_FAILED)
        answer = RawAnswer(status, str(code), int(result.info.iter))
        if status == STATUS_OPTIMAL:
            # z_u - z_l (rows) and z_bu - z_bl (bounds) are the signed multipliers of the
            # two-sided form, > 0 where the upper side binds; bounds come first
            parts = []
            if form.n_bounds:
                parts.append(np.asarray(result.z_bu) - np.asarray(result.z_bl))
            if form.n_general:
                parts.append(np.asarray(result.z_u) - np.asarray(result.z_l))
            signed = np.concatenate(parts) if parts else np.zeros(0)
            answer.x = np.array(result.x, dtype=float)
            answer.y = form.row_duals(signed)
            answer.y_eq = np.array(result.y, dtype=float) if qp.p else None
        return answer
