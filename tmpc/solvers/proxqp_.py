r"""ProxQP (proximal augmented Lagrangian, ProxSuite), called directly.

ProxQP's dense backend solves ``min ½xᵀHx + gᵀx`` s.t. ``A x = b``,
``l <= C x <= u`` and, when built with ``box_constraints=True``,
``l_box <= x <= u_box`` — the two-sided form of
:func:`tmpc.qp.twosided.to_two_sided`, which the adapter passes
(``form="one_sided"`` passes ``G z <= h`` with ``l = -inf`` instead, for
comparisons; measured setup + solve on one thread, two-sided is faster:
WHLIPBAL 0.30 against 0.46 ms, QUADCMPC 43 against 108 ms, LIPMWALK 0.18
against 0.19 ms). The ``backend`` setting (``"auto"``, ``"dense"``,
``"sparse"``) picks ``proxqp.dense`` or ``proxqp.sparse`` (which has no box
constraints: bounds become rows); ``auto`` follows
:func:`tmpc.solvers.support.use_sparse` (12x faster on QUADCMPC3).

Duals: stationarity reads ``Hx + g + Aᵀy + Cᵀz + z_box = 0``; ``z`` holds the
``n_in`` general multipliers and then the ``n`` box ones, positive when the
upper side binds — the signed convention of the two-sided form; ``y`` is
``y_eq``.

Warm start (checked with proxsuite 0.8.0): ``QP.solve(x, y, z)`` switches
the initial guess to ``WARM_START`` and consumes the primal and the duals —
with the exact ``(x, z)`` of a solved problem it stops at iteration 0, with
``x`` alone the duals start from zero (it may then need *more* iterations
than its equality-constrained cold start). ``warm_start.y`` is folded back
into signed multipliers per constraint. With box constraints, ProxQP's dense
``warm_start`` accepts only the ``n_in`` general multipliers, and a dual warm
start then fails to converge (max_iter on LIPMWALK5 from its exact ``(x, z)``);
so when ``warm_start.y`` is given the bounds are passed as general rows. A
warm-started solve that does not end optimal is retried cold. ``uses_primal_start`` and
``uses_dual_start`` are true; there is no working set (qpsolvers passes only
``x``).

Limits (checked with proxsuite 0.8.0): ProxQP has no wall-time limit, and its
``max_iter`` counts *outer* (proximal) iterations only: each runs up to
``max_iter_in`` inner ones (ProxQP's default 1 500). On an infeasible Crazyflie
QP (θ sampled × 5) ProxQP's primal infeasibility test never fires and the inner
loops run full: 819 084 iterations, 166 s dense, for 1 000 outer ones. The
adapter caps the inner loops at 20 (``max_iter_in``), which bounds a call by
``max_iter × max_iter_in = 20 000`` iterations (about 2 s on that QP); on
qpbenchmark's MPC problems and 60 sampled θ of each robot the answers and the
iteration counts are those of the default but for one Upkie θ (58 against 55
iterations). ``time_limit`` is accepted and only stops the cold retry after a
failed warm start (:meth:`~tmpc.solvers.base.Timer.expired`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, WarmStart
from tmpc.qp.twosided import TwoSidedForm
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map
from tmpc.solvers.limits import public_names
from tmpc.solvers.support import (
    bounds_as_rows,
    csc,
    limits_form,
    pop_form,
    signed_multipliers,
    use_sparse,
)


def _status_map(proxqp: Any) -> dict[Any, str]:
    """ProxQP's statuses as tmpc statuses."""
    return status_map(
        optimal=(proxqp.PROXQP_SOLVED,),
        infeasible=(proxqp.PROXQP_PRIMAL_INFEASIBLE,),
        unbounded=(proxqp.PROXQP_DUAL_INFEASIBLE,),
        max_iter=(proxqp.PROXQP_MAX_ITER_REACHED,),
    )


def _dual_start(form: TwoSidedForm, warm_start: WarmStart | None) -> NDArray[np.float64] | None:
    """ProxQP's ``z`` of the general rows from per-row duals ``y >= 0`` (no boxes)."""
    if warm_start is None or warm_start.y is None or not form.n_general:
        return None
    assert form.n_bounds == 0, "a dual warm start needs the bounds as rows"
    return signed_multipliers(form, warm_start.y)


def _build(proxqp: Any, qp: QP, form: TwoSidedForm, sparse: bool, options: dict[str, Any]) -> Any:
    """A ProxQP dense (with boxes) or sparse ``QP``, initialised with ``qp`` in ``form``."""
    general = (form.C, form.l, form.u) if form.n_general else (None, None, None)
    if sparse:
        solver = proxqp.sparse.QP(qp.n, qp.p, form.n_general)
        C = None if general[0] is None else csc(form.C)
        A = None if qp.A is None else csc(qp.A)
        _configure(solver, options)
        solver.init(csc(qp.P), qp.q, A, qp.b, C, general[1], general[2])
        return solver
    solver = proxqp.dense.QP(qp.n, qp.p, form.n_general, bool(form.n_bounds))
    _configure(solver, options)
    box = (form.lb, form.ub) if form.n_bounds else ()
    solver.init(qp.P, qp.q, qp.A, qp.b, *general, *box)
    return solver


def _configure(solver: Any, options: dict[str, Any]) -> None:
    """Silence ``solver`` and apply the backend ``options``."""
    solver.settings.verbose = False
    for key, value in options.items():
        setattr(solver.settings, key, value)


@register
class ProxqpAdapter(
    SolverAdapter,
    name="proxqp",
    module="proxsuite",
    consumes=("x", "y"),
    # ProxQP's default eps_abs = 1e-5 is far from the default profile; 1e-9
    # with the duality-gap check certifies every conformance problem.
    default_settings={
        "form": "two_sided",
        "backend": "auto",
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
        # a guard (ProxQP's default is 10 000): conformance problems need < 20
        "max_iter": 1000,
        # inner iterations per outer one (ProxQP's default 1 500): see the module doc
        "max_iter_in": 20,
    },
):
    """ProxQP's dense backend with box constraints, silent."""

    @classmethod
    def backend_options(cls) -> list[str]:
        """The fields of ProxQP's settings (the same for both backends)."""
        from proxsuite import proxqp

        return public_names(proxqp.dense.QP(1, 0, 0).settings)

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """ProxQP dense (with boxes) or sparse; a warm start that fails is retried cold."""
        from proxsuite import proxqp

        layout, options = pop_form(settings, "two_sided")
        sparse = use_sparse(qp, options.pop("backend", "auto"))
        with timer.setup:
            form = limits_form(qp, layout)  # crossed limits raise: answered "infeasible"
            if sparse or (warm is not None and warm.y is not None):
                form = bounds_as_rows(form, qp.n)  # the sparse backend has no boxes
            try:
                solver = _build(proxqp, qp, form, sparse, options)
            except (ValueError, RuntimeError, TypeError) as error:
                return RawAnswer.from_error(error)
            x_start = None if warm is None else warm.x
            z_start = _dual_start(form, warm)
            used = x_start is not None or z_start is not None
        statuses = _status_map(proxqp)
        with timer.solve:
            if used:
                solver.solve(x_start, None, z_start)
                failed = statuses.get(solver.results.info.status) != STATUS_OPTIMAL
                if failed and not timer.expired():  # retry cold
                    used = False
                    solver.settings.initial_guess = proxqp.EQUALITY_CONSTRAINED_INITIAL_GUESS
                    solver.solve()
            else:
                solver.solve()
        result = solver.results
        status = statuses.get(result.info.status, STATUS_FAILED)
        answer = RawAnswer(status, str(result.info.status), int(result.info.iter), used)
        if status == STATUS_OPTIMAL:
            # z: the n_in general multipliers, then the box ones, signed (> 0 upper side
            # binds); the two-sided form wants the bounds first
            z = np.asarray(result.z, dtype=float)
            signed = np.concatenate([z[form.n_general :], z[: form.n_general]])
            answer.x = np.array(result.x, dtype=float)
            answer.y = form.row_duals(signed)
            answer.y_eq = np.array(result.y, dtype=float) if qp.p else None
        return answer
