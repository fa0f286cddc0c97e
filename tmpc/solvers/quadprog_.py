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

Limits: ``solve_qp`` takes no option at all, neither an iteration nor a time
limit. The Goldfarb–Idnani dual method ends after finitely many steps for a
positive definite ``P`` (the dual objective increases at every full step, so no
working set comes back): its iterations are bounded by the method, not by a
setting. ``time_limit`` is accepted and has nothing to stop.
"""

from __future__ import annotations

import numpy as np

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_INFEASIBLE, STATUS_OPTIMAL, WarmStart
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register

_SINGULAR_P = (
    "quadprog's Goldfarb-Idnani method needs P positive definite; this P is singular "
    "(it raises 'matrix G is not positive definite')"
)


@register
class QuadprogAdapter(
    SolverAdapter,
    name="quadprog",
    in_extras=True,
    exact_vertex=True,
    conformance_exceptions=dict.fromkeys(
        ("QUADCMPC3", "QUADCMPC4", "flat_direction", "lp"), _SINGULAR_P
    ),
):
    """quadprog's ``solve_qp`` (dense, exact active set; needs ``P`` definite)."""

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """``solve_qp`` on ``C = [Aᵀ, -Gᵀ]``; "constraints are inconsistent" is infeasible."""
        import quadprog

        with timer.setup:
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
        with timer.solve:
            try:
                x, _, _, iterations, multipliers, _ = quadprog.solve_qp(P, a, C, b, qp.p)
            except ValueError as error:
                status = STATUS_INFEASIBLE if "inconsistent" in str(error) else STATUS_FAILED
                return RawAnswer.from_error(error, status)
        # without constraints quadprog still returns one (zero) multiplier;
        # C = [Aᵀ, -Gᵀ]: y is λ_in as it is, y_eq = -λ_eq (module docstring)
        multipliers = np.asarray(multipliers, dtype=float)[: qp.p + qp.m]
        return RawAnswer(
            STATUS_OPTIMAL,
            "ok",
            int(iterations[0]),
            x=np.asarray(x, dtype=float),
            y=multipliers[qp.p :].copy(),
            y_eq=-multipliers[: qp.p] if qp.p else None,
        )
