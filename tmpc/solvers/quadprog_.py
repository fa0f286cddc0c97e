r"""quadprog (Goldfarb–Idnani dual active set), called directly (an extra solver).

quadprog solves ``min ½xᵀGx - aᵀx`` s.t. ``Cᵀx >= b`` with the first ``meq``
columns of ``C`` equalities. tmpc passes ``G = P``, ``a = -q``,
``C = [Aᵀ, -Gᵀ]``, ``b = [b, -h]``, ``meq = p``.

Duals: quadprog's Lagrange multipliers ``λ >= 0`` (free on equalities) satisfy
``P x + q = C λ``, i.e. ``P x + q + Gᵀλ_in - Aᵀλ_eq = 0``: tmpc's ``y`` is
``λ_in`` and ``y_eq = -λ_eq``.

Limits: the method needs ``P`` positive *definite* (it starts from the
unconstrained minimiser ``-P⁻¹q``); a singular ``P`` raises "matrix G is not
positive definite", reported as a failure (the quadruped QUADCMPC problems of
the conformance set, and any LP-like flat direction). quadprog has no warm
start (the Python ``solve_qp`` takes none): nothing is consumed. Its
"constraints are inconsistent" error is reported as infeasible; the other
failures are passed to :func:`tmpc.solvers.support.diagnosed`, so an
unbounded QP (singular ``P``) is reported as such.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_INFEASIBLE, STATUS_OPTIMAL, Solution, WarmStart
from tmpc.solvers.base import SolverAdapter, register
from tmpc.solvers.support import diagnosed


@register
class QuadprogAdapter(SolverAdapter):
    """quadprog's ``solve_qp`` (dense, exact active set; needs ``P`` definite)."""

    name = "quadprog"
    module = "quadprog"
    install_hint = "pip install quadprog (or pip install 'tmpc[extras]')"
    default_settings: ClassVar[dict[str, Any]] = {}

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import quadprog

        start = time.perf_counter()
        parts, rhs = [], []
        if qp.A is not None:
            assert qp.b is not None
            parts.append(qp.A)
            rhs.append(qp.b)
        if qp.m:
            parts.append(-qp.G)
            rhs.append(-qp.h)
        C = np.ascontiguousarray(np.vstack(parts).T) if parts else None
        b = np.concatenate(rhs) if rhs else None
        P = np.ascontiguousarray(qp.P)
        a = np.ascontiguousarray(-qp.q)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        try:
            x, _, _, iterations, multipliers, _ = quadprog.solve_qp(P, a, C, b, qp.p, **settings)
        except ValueError as error:
            status = STATUS_INFEASIBLE if "inconsistent" in str(error) else STATUS_FAILED
            failed = Solution(
                None, None, None, status, self.name, -1, setup_time,
                time.perf_counter() - start, raw_status=f"ValueError: {error}",
            )  # fmt: skip
            return diagnosed(failed, qp)
        solve_time = time.perf_counter() - start
        # without constraints quadprog still returns one (zero) multiplier
        multipliers = np.asarray(multipliers, dtype=float)[: qp.p + qp.m]
        return Solution(
            x=np.asarray(x, dtype=float),
            y=multipliers[qp.p :].copy(),
            y_eq=-multipliers[: qp.p] if qp.p else None,
            status=STATUS_OPTIMAL,
            solver=self.name,
            iterations=int(iterations[0]),
            setup_time=setup_time,
            solve_time=solve_time,
            raw_status="ok",
        )
