r"""HiGHS (active-set QP solver), called directly through ``highspy``.

HiGHS solves ``min ½xᵀQx + cᵀx`` s.t. ``L <= A x <= U``, ``l <= x <= u`` with
the Hessian's lower triangle in CSC. tmpc's one-sided rows go in the
two-sided form (:func:`tmpc.qp.twosided.to_two_sided`: single-variable
rows become column bounds, ``±g`` pairs one ranged row), equalities are rows
with ``L = U = b``. Setting ``form="one_sided"`` passes ``G z <= h`` as it is
instead (for comparisons): measured setup + solve on one thread over
qpbenchmark's MPC problems, the two-sided form is faster (median WHLIPBAL
0.60 against 1.99 ms, LIPMWALK 0.91 against 1.07 ms).

Duals: HiGHS's row and column duals are ``≤ 0`` when an upper limit binds
(``c + Qx - Aᵀρ - κ = 0``), so the signed multipliers in the DAQP convention
of :class:`~tmpc.qp.twosided.TwoSidedForm` are ``-ρ`` and ``-κ``.

Warm start (checked with highspy 1.16.0): ``setSolution`` alone is ignored
by the QP solver (same iteration count); the QP solver hot-starts only when
``qp_allow_hot_start`` is on and *both* a primal point and a valid basis are
set. The adapter therefore uses ``warm_start.x`` with a basis whose nonbasic
(active) constraints are the guessed working set (or, without one, the rows
tight at ``x``), keeping only constraints that hold with equality at ``x``:
HiGHS trusts the pair, and an inconsistent one (tested: ``x = 0`` with the
true basis) returns a wrong point with status optimal. A hot start that does
not end optimal is retried cold. ``uses_primal_start`` and
``uses_working_set`` are true; without ``x`` nothing is consumed, nor when
the model has no rows at all (only column bounds: the hot start then changes
neither the iterations nor the answer, so it is not passed).

Silence: ``output_flag = False`` on each instance; the banner HiGHS prints
when the first instance of a process is built is swallowed at fd level.
``qp_regularization_value`` (``1e-7`` added to the Hessian by default) is set
to 0, which certifies the LIPMWALK problems that the regularised Hessian
misses at the default profile.

Limits: ``qp_iteration_limit`` and HiGHS's own ``time_limit`` (seconds, which the
common ``time_limit`` setting becomes); a run they stop ends ``"max_iter"``
("Iteration limit reached", "Time limit reached").
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, WarmStart
from tmpc.qp.twosided import TwoSidedForm
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map
from tmpc.solvers.limits import public_names
from tmpc.solvers.support import limits_form, lower_csc, pop_form, silenced

#: Relative slack under which a constraint counts as tight at the warm-start point.
TIGHT_TOLERANCE = 1e-9


def _status_map(highspy: Any) -> dict[Any, str]:
    """HiGHS's model statuses as tmpc statuses."""
    status = highspy.HighsModelStatus
    return status_map(
        optimal=(status.kOptimal,),
        infeasible=(status.kInfeasible,),
        unbounded=(status.kUnbounded, status.kUnboundedOrInfeasible),
        max_iter=(status.kIterationLimit, status.kTimeLimit),
    )


def _model(highspy: Any, qp: QP, form: TwoSidedForm) -> Any:
    """A ``HighsModel``: column bounds, ranged rows then equalities, lower-triangle Hessian."""
    n, inf = qp.n, highspy.kHighsInf
    rows = form.C if qp.A is None else np.vstack([form.C, qp.A])
    lower = np.concatenate([form.l, qp.b if qp.p else np.zeros(0)])
    upper = np.concatenate([form.u, qp.b if qp.p else np.zeros(0)])
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, rows.shape[0]
    lp.col_cost_ = qp.q
    lp.col_lower_ = np.maximum(form.lb, -inf) if form.n_bounds else np.full(n, -inf)
    lp.col_upper_ = np.minimum(form.ub, inf) if form.n_bounds else np.full(n, inf)
    lp.row_lower_, lp.row_upper_ = np.maximum(lower, -inf), np.minimum(upper, inf)
    matrix = sp.csc_matrix(rows)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n, rows.shape[0]
    lp.a_matrix_.start_, lp.a_matrix_.index_ = matrix.indptr, matrix.indices
    lp.a_matrix_.value_ = matrix.data
    hessian = highspy.HighsHessian()
    lower_triangle = lower_csc(qp.P)
    hessian.dim_, hessian.format_ = n, highspy.HessianFormat.kTriangular
    hessian.start_, hessian.index_ = lower_triangle.indptr, lower_triangle.indices
    hessian.value_ = lower_triangle.data
    model = highspy.HighsModel()
    model.lp_, model.hessian_ = lp, hessian
    return model


def _hot_start(highspy: Any, qp: QP, form: TwoSidedForm, warm_start: WarmStart) -> tuple[Any, Any]:
    """``(HighsSolution, HighsBasis)`` consistent with ``warm_start.x`` (see module doc)."""
    assert warm_start.x is not None
    x = np.asarray(warm_start.x, dtype=float)
    slack = qp.h - qp.G @ x
    tight = np.abs(slack) <= TIGHT_TOLERANCE * np.maximum(np.abs(qp.h), 1.0)
    guess = tight if warm_start.active is None else tight & warm_start.active
    side = form.working_set(guess)
    status = highspy.HighsBasisStatus
    names = np.array([status.kBasic, status.kUpper, status.kLower], dtype=object)
    n_bounds = form.n_bounds
    col = names[side[:n_bounds]] if n_bounds else np.full(qp.n, status.kBasic, dtype=object)
    row = list(names[side[n_bounds:]]) + [status.kUpper] * qp.p
    basis = highspy.HighsBasis()
    basis.col_status, basis.row_status, basis.valid = list(col), row, True
    solution = highspy.HighsSolution()
    solution.col_value = list(x)
    row_value = form.C @ x
    solution.row_value = list(row_value) + (list(qp.A @ x) if qp.A is not None else [])
    solution.value_valid = True
    return solution, basis


def _run(
    highspy: Any,
    qp: QP,
    form: TwoSidedForm,
    model: Any,
    options: dict[str, Any],
    warm_start: WarmStart | None,
    timer: Timer,
) -> Any:
    """A fresh HiGHS instance run on ``model``, hot-started from ``warm_start`` if given."""
    with timer.setup:
        highs = highspy.Highs()
        highs.setOptionValue("output_flag", False)
        for key, value in options.items():
            highs.setOptionValue(key, value)
        highs.passModel(model)
        if warm_start is not None:
            solution, basis = _hot_start(highspy, qp, form, warm_start)
            highs.setOptionValue("qp_allow_hot_start", True)
            highs.setSolution(solution)
            highs.setBasis(basis)
    with timer.solve:
        highs.run()
    return highs


def _answer(highs: Any, qp: QP, form: TwoSidedForm, status: str, hot: bool) -> RawAnswer:
    """The answer of a HiGHS instance that has run, in tmpc's conventions."""
    iterations = int(highs.getInfo().qp_iteration_count)
    raw = highs.modelStatusToString(highs.getModelStatus())
    answer = RawAnswer(status, raw, iterations, hot)
    if status != STATUS_OPTIMAL:
        return answer
    result = highs.getSolution()
    # HiGHS's duals are <= 0 where an upper limit binds: -ρ and -κ are the signed
    # multipliers of the two-sided form (bounds first, then general rows, then equalities)
    row_dual = -np.asarray(result.row_dual, dtype=float)
    col_dual = -np.asarray(result.col_dual, dtype=float)
    n_general = form.n_general
    signed: NDArray[np.float64] = np.concatenate(
        [col_dual if form.n_bounds else np.zeros(0), row_dual[:n_general]]
    )
    answer.x = np.asarray(result.col_value, dtype=float)
    answer.y = form.row_duals(signed)
    answer.y_eq = row_dual[n_general:].copy() if qp.p else None
    return answer


@register
class HighsAdapter(
    SolverAdapter,
    name="highs",
    module="highspy",
    consumes=("x", "active"),
    conformance_exceptions=dict.fromkeys(
        ("QUADCMPC3", "QUADCMPC4"),
        "HiGHS 1.16's active-set QP solver ends with primal infeasibilities ~1e-4 on this "
        "singular-Hessian quadruped QP and reports 'Solve error' (with or without presolve, "
        "with any qp_regularization_value; with 1e-9 it cycles)",
    ),
    default_settings={
        "form": "two_sided",
        "qp_regularization_value": 0.0,
        "primal_feasibility_tolerance": 1e-9,
        "dual_feasibility_tolerance": 1e-9,
        # a guard: on a singular Hessian HiGHS can cycle (seen on QUADCMPC with a
        # 1e-9 regularisation); qpbenchmark's MPC problems need < 600 iterations
        "qp_iteration_limit": 10_000,
    },
    time_limit_option="time_limit",
):
    """HiGHS's QP solver through ``highspy``, silent, on the two-sided form."""

    @classmethod
    def backend_options(cls) -> set[str]:
        """HiGHS's option names: those ``writeOptions`` lists and those of ``getOptions``."""
        import highspy

        with silenced():
            highs = highspy.Highs()
        highs.setOptionValue("output_flag", False)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "options.txt"
            highs.writeOptions(str(path))
            lines = path.read_text().splitlines()
        listed = {line.split("=")[0].strip() for line in lines if "=" in line and line[0] != "#"}
        return listed | set(public_names(highs.getOptions()))

    def __init__(self) -> None:
        import highspy

        with silenced():  # the once-per-process banner
            highspy.Highs()

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """A fresh HiGHS instance per run; a hot start that does not end optimal is retried cold."""
        import highspy

        layout, options = pop_form(settings, "two_sided")
        with timer.setup:
            form = limits_form(qp, layout)  # crossed limits raise: answered "infeasible"
            model = _model(highspy, qp, form)
            # HiGHS ignores a hot start when the model has no rows (only column
            # bounds): same iterations and answer for any x (tested on WHLIPBAL0)
            rows = form.n_general + qp.p
            hot = warm is not None and warm.x is not None and rows > 0
        statuses = _status_map(highspy)
        highs = _run(highspy, qp, form, model, options, warm if hot else None, timer)
        status = statuses.get(highs.getModelStatus(), STATUS_FAILED)
        if hot and status != STATUS_OPTIMAL and not timer.expired():  # go cold
            hot = False
            highs = _run(highspy, qp, form, model, options, None, timer)
            status = statuses.get(highs.getModelStatus(), STATUS_FAILED)
        return _answer(highs, qp, form, status, hot)
