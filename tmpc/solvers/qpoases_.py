"""qpOASES (online active-set) through tmpc's own binding, cold, warm or hot-started.

The QP goes to qpOASES as simple bounds, two-sided general rows and equality
rows (``lbA = ubA``), see :mod:`tmpc.solvers.qpoases_binding`; problems
without general rows use ``QProblemB``, the others ``QProblem``.

* **Cold**: ``QProblem::init`` from an empty working set.
* **Warm**: ``WarmStart.active`` becomes the guessed status of every bound and
  constraint (``TwoSidedForm.working_set``; equalities always active),
  ``WarmStart.x`` / ``WarmStart.y`` the primal / dual start of ``init``. A warm
  start qpOASES rejects (e.g. a linearly dependent working set) is followed by
  a cold ``init`` and ``warm_start_used = False``. A dual start that qpOASES
  leaves in ``y`` for a row it never admits to its working set (an all-zero or
  dependent row) is dropped and the QP solved again from the rest.
* **Hot**: :class:`QpoasesSequence` solves a sequence of QPs that share
  ``P, G, A`` with ``QProblem::hotstart`` (previous working set and
  factorisation, new ``q, h, b``).

Options: qpOASES' ``mpc`` preset (``default_settings["preset"]``). On
qpbenchmark's 62 MPC problems every preset certifies every cold answer at
tmpc's ``high`` profile, but ``default`` and ``reliable`` start from *all
bounds at their lower limit* (``initialStatusBounds = ST_LOWER``): 64-69
working-set changes on WHLIPBAL, whose optimum has at most 3 active rows, and
1295-1528 on QUADCMPC, against 0-3 and 0 with ``mpc`` (an empty initial working
set, equalities always active). Measured once on the 2-core development
machine, median solve: WHLIPBAL 0.50 ms (default) vs 0.028 ms (mpc), LIPMWALK
0.16 vs 0.033 ms, QUADCMPC 3-6 s vs 0.1 s. ``mpc`` regularises a singular
Hessian (``H + εI``), which turns an unbounded QP into a huge finite answer:
when a regularised answer is not even certified at the ``low`` profile, the QP
is solved again with the unregularised ``default`` preset, whose curvature
tests report unboundedness (``unregularised_fallback``).

Limits: ``max_wsr`` working-set recalculations per ``init``/``hotstart`` and
qpOASES' own wall-time limit ``cputime`` (the ``max_cpu_time`` setting, which the
common ``time_limit`` becomes); both stop with ``RET_MAX_NWSR_REACHED``, reported
``"max_iter"`` (with "time limit" in ``raw_status`` when the clock stopped it).
qpOASES does not always tell an unbounded QP from a stall: on an LP with a free
descent direction (``P = 0``) the unregularised solve runs out of working-set
recalculations. A ``"failed"`` or ``"max_iter"`` answer is therefore diagnosed by
the linear programs of :func:`tmpc.solvers.support.diagnosed` (``detects_infeasibility``
is false).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tmpc.errors import SolverNotAvailableError
from tmpc.qp.certificate import PROFILES, certify
from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_OPTIMAL,
    Solution,
    WarmStart,
)
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register
from tmpc.solvers.limits import public_names
from tmpc.solvers.qpoases_binding import (
    EXTENSION,
    INSTALL_HINT,
    RUN_SETTINGS,
    QpoasesData,
    build_options,
    dual_start,
    guessed_statuses,
    hotstart_limits,
    load_extension,
    max_wsr,
    stale_duals,
    status_of,
    tmpc_duals,
    to_qpoases,
)

__all__ = ["QpoasesAdapter", "QpoasesSequence", "solve_init"]

#: A regularised answer failing this profile is re-solved without regularisation.
REGULARISED_CHECK = PROFILES["low"]
FALLBACK_PRESET = "default"


def _answer(
    result: Any, data: QpoasesData, iterations: int, warm: bool, limit: float | None
) -> RawAnswer:
    """One ``init``/``hotstart`` result in tmpc's conventions (duals: :func:`tmpc_duals`).

    ``limit`` is the ``max_cpu_time`` the call had (``None``: none).
    """
    status = status_of(result)
    message = f"{result.return_value}: {result.message}"
    if status == STATUS_MAX_ITER and limit is not None and result.cpu_time >= limit:
        message += f" (time limit max_cpu_time = {limit:g} s reached)"
    answer = RawAnswer(status, message, iterations, warm)
    if answer.status == STATUS_OPTIMAL:
        answer.x = np.asarray(result.x)
        answer.y, answer.y_eq = tmpc_duals(data, result.y)
    return answer


def _init_arguments(data: QpoasesData, warm_start: WarmStart | None) -> dict[str, Any]:
    """``init``'s guessed statuses and primal / dual start from ``warm_start``."""
    arguments: dict[str, Any] = {}
    if warm_start is None:
        return arguments
    guess = None
    if warm_start.active is not None:
        guess = guessed_statuses(data, warm_start.active)
        arguments.update(guess)
    if warm_start.x is not None:
        arguments["x0"] = np.asarray(warm_start.x, dtype=float)
    if warm_start.y is not None:
        arguments["y0"] = dual_start(data, np.asarray(warm_start.y, dtype=float), guess)
    return arguments


def _regularised_failure(qp: QP, result: Any, answer: RawAnswer) -> bool:
    """True when a regularised solve's answer is no optimum of ``qp`` at all."""
    if not result.regularised or answer.x is None:
        return False
    certificate = certify(qp, answer.x, answer.y, REGULARISED_CHECK, y_eq=answer.y_eq)
    return not certificate.optimal


def solve_init(
    qp: QP, warm_start: WarmStart | None, settings: dict[str, Any], timer: Timer
) -> tuple[RawAnswer, Any, QpoasesData | None]:
    """``init`` of a fresh qpOASES solver: ``(answer, solver, data)``.

    ``answer.iterations`` and ``timer.solve`` cover every ``init`` it took (a
    rejected warm start, the unregularised fallback); ``timer.setup`` the
    conversion of ``qp``.
    """
    if qp.n == 0:
        return RawAnswer(STATUS_FAILED, "n = 0"), None, None
    with timer.setup:
        ext = load_extension()
        data = to_qpoases(qp)
        use_b = bool(settings.get("use_qproblemb", True))
        solver = ext.Solver(data.n, data.nC, build_options(settings), use_b)
        problem = data.problem()
        problem.update(max_wsr=max_wsr(settings, data.n, data.nC))
        limit = settings.get("max_cpu_time")
        problem.update(max_cpu_time=limit)
        warm = _init_arguments(data, warm_start)
    with timer.solve:
        result = solver.init(**problem, **warm)
        iterations, notes = result.nwsr, []
        if "y0" in warm and stale_duals(result) and not timer.expired():
            notes.append("the dual start left duals outside the working set, solved without it")
            del warm["y0"]
            result = solver.init(**problem, **warm)
            iterations += result.nwsr
        failed = status_of(result) in (STATUS_FAILED, STATUS_MAX_ITER)
        if warm and failed and not timer.expired():
            notes.append(f"warm start rejected ({result.message}), solved cold")
            warm = {}
            result = solver.init(**problem)
            iterations += result.nwsr
        answer = _answer(result, data, iterations, bool(warm), limit)
        fallback = bool(settings.get("unregularised_fallback", True)) and not timer.expired()
        if fallback and _regularised_failure(qp, result, answer):
            notes.append(f"regularised answer not optimal, re-solved with preset {FALLBACK_PRESET}")
            plain = {**settings, "preset": FALLBACK_PRESET, "enableRegularisation": False}
            solver = ext.Solver(data.n, data.nC, build_options(plain), use_b)
            result = solver.init(**problem)
            answer = _answer(result, data, iterations + result.nwsr, False, limit)
    answer.raw_status = "; ".join([answer.raw_status, *notes])
    return answer, solver, data


@register
class QpoasesAdapter(
    SolverAdapter,
    name="qpoases",
    module=EXTENSION,
    install_hint=INSTALL_HINT,
    consumes=("x", "y", "active"),
    # not exact_vertex: the "mpc" preset regularises an ill-conditioned P, and its
    # certified answers then sit up to ~1e-6 (cold) or 1e-4 (hot) off the vertex
    # (Atlas, measured by the sweep), so they are polished like interior-point ones
    persistent_workspace=True,
    time_limit_option="max_cpu_time",
    default_settings={
        "preset": "mpc",
        "max_wsr": None,
        "use_qproblemb": True,
        "unregularised_fallback": True,
    },
):
    """qpOASES through tmpc's binding: cold or warm ``init`` of a fresh ``QProblem``.

    For a sequence of QPs with the same matrices, :meth:`sequence` returns a
    :class:`QpoasesSequence` that hot-starts each solve from the previous one.

    Settings: ``preset`` (``"mpc"``, ``"default"``, ``"reliable"``, ``"fast"``),
    ``max_wsr`` (working-set recalculations; ``None``: ``10 (n + nC) + 100``),
    ``max_cpu_time`` (seconds per ``init``/``hotstart``; the ``time_limit`` setting
    unless given), ``use_qproblemb``
    (``QProblemB`` for bound-only QPs; on WHLIPBAL 1.75× faster than ``QProblem``
    with the default preset, 1.15× with ``mpc``), ``unregularised_fallback``
    (see the module docstring), and any qpOASES ``Options`` field by its name
    (e.g. ``terminationTolerance``).
    """

    @classmethod
    def backend_options(cls) -> list[str]:
        """The run settings of the binding and the fields of qpOASES' ``Options``."""
        return [*RUN_SETTINGS, *public_names(load_extension().Options("mpc"))]

    @classmethod
    def available(cls) -> bool:
        """True when the binding and its qpOASES library load."""
        try:
            load_extension()
        except SolverNotAvailableError:
            return False
        return True

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """A cold or warm ``init`` of a fresh qpOASES solver (:func:`solve_init`)."""
        return solve_init(qp, warm, settings, timer)[0]

    @staticmethod
    def sequence(settings: dict[str, Any] | None = None) -> QpoasesSequence:
        """A hot-starting solver for QPs that share ``P``, ``G`` and ``A``."""
        return QpoasesSequence(settings)


class QpoasesSequence:
    """Solve a sequence of QPs with the same ``P``, ``G``, ``A`` by hot starts.

    The first :meth:`solve`, any solve whose matrices or row structure differ
    from the previous QP's, and any solve after a non-optimal one run
    ``QProblem::init`` (warm-started from ``warm_start`` if given). Every other
    solve runs ``QProblem::hotstart`` with the new ``q, h, b``: it starts from
    the previous optimal working set, reuses its factorisation, ignores
    ``warm_start`` and reports ``warm_start_used = True``. Answers are raw,
    like :meth:`QpoasesAdapter.solve`: certify them with :func:`tmpc.qp.certificate.certify`.
    Not thread-safe: one sequence per thread.

    Parameters
    ----------
    settings:
        Overrides of :attr:`QpoasesAdapter.default_settings`, checked here (an
        unknown key raises :class:`~tmpc.errors.ConfigError`, not mid-sequence).
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.settings, self.time_limit = QpoasesAdapter.backend_settings(settings or {})
        build_options(self.settings)  # a bad preset or option value fails here too
        self._solver: Any = None
        self._data: QpoasesData | None = None
        self._qp: QP | None = None

    def reset(self) -> None:
        """Forget the previous solve: the next one is an ``init``."""
        self._solver = self._data = self._qp = None

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Solution:
        """Hot-start from the previous QP when its matrices match, otherwise ``init``."""
        timer = Timer(self.time_limit)
        if self._data is None or not self._same_matrices(qp):
            answer, self._solver, self._data = solve_init(qp, warm_start, self.settings, timer)
        else:
            answer = self._hotstart(qp, self._data, timer)
        if answer.status == STATUS_OPTIMAL:
            self._qp = qp
        else:
            self.reset()
        return QpoasesAdapter.to_solution(qp, answer, timer)

    def _same_matrices(self, qp: QP) -> bool:
        """True when ``qp`` has the previous QP's sizes, ``P``, ``G``, ``A`` and row pairs."""
        old = self._qp
        if old is None or (qp.n, qp.m, qp.p) != (old.n, old.m, old.p):
            return False
        pairs = [(qp.P, old.P), (qp.G, old.G), (qp.rows.pair, old.rows.pair)]
        if qp.A is not None and old.A is not None:  # same p: both or neither
            pairs.append((qp.A, old.A))
        return all(new is was or np.array_equal(new, was) for new, was in pairs)

    def _hotstart(self, qp: QP, data: QpoasesData, timer: Timer) -> RawAnswer:
        """``hotstart`` with ``qp``'s vectors; an ``init`` afresh when qpOASES loses its way."""
        with timer.setup:
            limits = hotstart_limits(data, qp.h, qp.b)
            g = np.ascontiguousarray(qp.q)
            budget = max_wsr(self.settings, data.n, data.nC)
            crossed = sum(
                int(np.count_nonzero(limits[low] > limits[up]))
                for low, up in (("lb", "ub"), ("lbA", "ubA"))
                if limits[low] is not None
            )
        if crossed:  # qpOASES' hotstart may claim success on crossed limits: never call it
            why = f"hotstart skipped: {crossed} constraint(s) with lower limit > upper limit"
            return RawAnswer(STATUS_INFEASIBLE, why, 0)
        limit = self.settings.get("max_cpu_time")
        with timer.solve:
            result = self._solver.hotstart(g, **limits, max_wsr=budget, max_cpu_time=limit)
            answer = _answer(result, data, result.nwsr, True, limit)
        answer.raw_status = f"hotstart {answer.raw_status}"
        lost = answer.status == STATUS_FAILED or (
            self.settings.get("unregularised_fallback", True)
            and _regularised_failure(qp, result, answer)
        )
        if lost and not timer.expired():  # solve afresh (its time and iterations add up)
            retry, self._solver, self._data = solve_init(qp, None, self.settings, timer)
            retry.iterations += answer.iterations
            retry.raw_status = f"{answer.raw_status}; then init: {retry.raw_status}"
            return retry
        return answer
