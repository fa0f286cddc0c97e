r"""CVXOPT (primal-dual interior point, ``solvers.qp`` → ``coneqp``), called directly.

CVXOPT solves :math:`\min \tfrac12 x^\top P x + q^\top x` s.t. ``G x + s = h``,
``s >= 0``, ``A x = b`` — tmpc's form as it is, so no conversion beyond dense
``cvxopt.matrix`` copies (sparse ``spmatrix`` data is not faster here: measured
on one thread, QUADCMPC3 83 against 55 ms, WHLIPBAL0 1.7 against 0.9 ms).
Its duals ``z`` (of ``G``) and ``y`` (of ``A``) satisfy
``P x + q + Gᵀz + Aᵀy = 0`` with ``z >= 0``: they are tmpc's ``y`` and
``y_eq`` unchanged.

Warm start (checked with cvxopt 1.3.3, ``coneprog.coneqp``): ``initvals``
is consumed — ``x``, the slack ``s`` and the duals ``z``, ``y`` replace the
default starting point (``x = 0``, ``s = z = 1``). qpsolvers passes only
``x``, which *increases* the iteration count because ``s`` stays at 1; this
adapter passes ``x`` with its slack ``s = max(h - G x, ε)`` and, when
``warm_start.y`` is given, ``z = max(y, ε)`` (the cone interior).
``uses_primal_start`` and ``uses_dual_start`` are true; there is no working
set. A warm-started solve that does not end optimal is retried cold
(``warm_start_used`` is then false).

``coneqp`` has no infeasibility or unboundedness detection: it returns
``"unknown"`` or raises ``ValueError`` (singular KKT system). The adapter
then asks :func:`tmpc.solvers.support.diagnose_failure` (two small LPs) which
it is; that time is included in ``solve_time``.

Limits: ``coneqp`` has no wall-time limit; ``maxiters`` (interior-point
iterations) alone bounds a call, reported ``"max_iter"``. The ``time_limit``
setting is accepted and only stops the cold retry after a failed warm start.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_MAX_ITER, STATUS_OPTIMAL, WarmStart
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register

#: Smallest slack / dual handed to CVXOPT in a warm start (it needs the interior).
INTERIOR_MARGIN = 1e-8
#: The options ``coneqp`` reads (``show_progress`` is the adapter's: always off).
CONEQP_OPTIONS = ("abstol", "reltol", "feastol", "maxiters", "refinement", "kktreg", "debug")


def _initial_values(qp: QP, warm_start: WarmStart | None, matrix: Any) -> dict[str, Any] | None:
    """CVXOPT's ``initvals``: ``x`` with its slack, ``z`` from ``y``, kept inside the cone."""
    if warm_start is None or (warm_start.x is None and warm_start.y is None):
        return None
    values: dict[str, Any] = {}
    scale = max(float(np.abs(qp.h).max(initial=0.0)), 1.0)
    if warm_start.x is not None:
        values["x"] = matrix(np.asarray(warm_start.x, dtype=float))
        if qp.m:
            slack = np.maximum(qp.h - qp.G @ warm_start.x, INTERIOR_MARGIN * scale)
            values["s"] = matrix(slack)
    if warm_start.y is not None and qp.m:
        values["z"] = matrix(np.maximum(np.asarray(warm_start.y, dtype=float), INTERIOR_MARGIN))
    return values


@register
class CvxoptAdapter(
    SolverAdapter,
    name="cvxopt",
    consumes=("x", "y"),
    # CVXOPT's defaults are abstol 1e-7, reltol 1e-6, feastol 1e-7; one decade
    # tighter certifies every conformance problem at the default profile.
    default_settings={"abstol": 1e-8, "reltol": 1e-8, "feastol": 1e-8, "maxiters": 100},
):
    """CVXOPT's ``solvers.qp`` with dense matrices, silent."""

    @classmethod
    def backend_options(cls) -> tuple[str, ...]:
        """The options ``coneqp`` reads (:data:`CONEQP_OPTIONS`)."""
        return CONEQP_OPTIONS

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """``solvers.qp`` (``coneqp``) on dense data; a warm start that fails is retried cold."""
        from cvxopt import matrix, solvers

        with timer.setup:
            args = [matrix(qp.P), matrix(qp.q)]
            constraints: dict[str, Any] = {}
            if qp.m:
                constraints["G"], constraints["h"] = matrix(qp.G), matrix(qp.h)
            if qp.A is not None:
                assert qp.b is not None
                constraints["A"], constraints["b"] = matrix(qp.A), matrix(qp.b)
            initvals = _initial_values(qp, warm, matrix)
            options = {**settings, "show_progress": False}
        with timer.solve:
            try:
                result = solvers.qp(*args, initvals=initvals, options=options, **constraints)
                if initvals is not None and result["status"] != "optimal" and not timer.expired():
                    initvals = None  # a poor start: solve cold before giving up
                    result = solvers.qp(*args, options=options, **constraints)
            except (ValueError, ArithmeticError) as error:  # e.g. a singular KKT system
                return RawAnswer.from_error(error)
        raw = str(result["status"])
        iterations = int(result.get("iterations", -1))
        if raw != "optimal":
            limit = iterations >= int(options.get("maxiters", 100))
            return RawAnswer(STATUS_MAX_ITER if limit else STATUS_FAILED, raw, iterations)
        # z (of G, >= 0) and y (of A) are tmpc's y and y_eq unchanged
        return RawAnswer(
            STATUS_OPTIMAL,
            raw,
            iterations,
            initvals is not None,
            x=np.array(result["x"]).ravel(),
            y=np.array(result["z"]).ravel() if qp.m else np.zeros(0),
            y_eq=np.array(result["y"]).ravel() if qp.p else None,
        )
