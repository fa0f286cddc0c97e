"""Bounded calls and clean failures, for every solver.

* ``time_limit``: accepted by every adapter, passed as the backend's own wall-time
  limit where it has one (a limit far below the solve stops it, ``"max_iter"``
  with the reason in ``raw_status``), and every adapter caps its iterations.
* An unknown settings key raises ``ConfigError`` naming the key, the solver and
  the keys it accepts, from ``solve`` and from the persistent workspaces.
* Infeasible and unbounded QPs raise ``InfeasibleProblemError`` /
  ``UnboundedProblemError`` from every solver, DAQP's inconsistent equalities
  and qpOASES' unbounded LPs included.
* The infeasible Crazyflie QP on which ProxQP ran for minutes returns, for every
  solver, cold and warm (in a subprocess under a generous timeout, as in
  ``tests/test_infeasible.py``: counted, not timed).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from bounded_case import run_bounded

from tmpc.errors import ConfigError, InfeasibleProblemError, UnboundedProblemError
from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_INFEASIBLE, STATUS_MAX_ITER, STATUS_UNBOUNDED
from tmpc.solvers import EXTRA_SOLVERS, SOLVERS, available_solvers, get_adapter, solve
from tmpc.solvers import base as solvers_base
from tmpc.solvers.daqp_ import DaqpSequence
from tmpc.solvers.limits import DEFAULT_TIME_LIMIT, LONGEST_LIMIT, TIME_LIMIT, Timer
from tmpc.solvers.qpoases_ import QpoasesSequence

INSTALLED = available_solvers()
ALL = [s for s in SOLVERS + EXTRA_SOLVERS if s in INSTALLED or s in SOLVERS]
#: Each backend's own wall-time option (``None``: it has none, iterations bound it).
NATIVE_TIME_LIMIT = {
    "cvxopt": None,
    "daqp": "time_limit",
    "ecos": None,
    "highs": "time_limit",
    "piqp": None,
    "proxqp": None,
    "qpoases": "max_cpu_time",
    "osqp": "time_limit",
    "clarabel": "time_limit",
    "quadprog": None,
}
#: The iteration caps of ``default_settings`` (qpOASES: ``None`` means 10 (n + nC) + 100;
#: quadprog takes no option, its dual active-set method ends by construction).
ITERATION_CAPS = {
    "cvxopt": ("maxiters",),
    "daqp": ("iter_limit",),
    "ecos": ("max_iters",),
    "highs": ("qp_iteration_limit",),
    "piqp": ("max_iter",),
    "proxqp": ("max_iter", "max_iter_in"),  # outer iterations, inner ones per outer
    "qpoases": ("max_wsr",),
    "osqp": ("max_iter",),
    "clarabel": ("max_iter",),
    "quadprog": (),
}
#: One backend option per solver that the adapter passes through (not a default).
BACKEND_OPTION = {
    "cvxopt": ("refinement", 1),
    "daqp": ("cycle_tol", 10),
    "ecos": ("nitref", 9),
    "highs": ("random_seed", 1),
    "piqp": ("preconditioner_iter", 10),
    "proxqp": ("nb_iterative_refinement", 10),
    "qpoases": ("terminationTolerance", 1e-10),
    "osqp": ("adaptive_rho", True),
    "clarabel": ("equilibrate_enable", True),
}

E2 = np.eye(2)
#: QPs without a feasible point: crossed limits of one variable, general rows,
#: inconsistent equalities (x0 = 0 and x0 = 1), an equality against an inequality.
INFEASIBLE = {
    "crossed_bounds": QP(E2, np.zeros(2), [[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0]),
    "general_rows": QP(E2, np.zeros(2), [[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [-1.0, 0.0, 0.0]),
    "inconsistent_equalities": QP(E2, np.zeros(2), None, None, [[1.0, 0.0], [1.0, 0.0]],
                                  [0.0, 1.0]),
    "equality_against_row": QP(E2, np.zeros(2), [[1.0, 0.0]], [0.0], [[1.0, 0.0]], [1.0]),
}  # fmt: skip
#: QPs whose objective falls without bound: P = diag(1, 0) with nothing on x1 (with a
#: row, without rows, beside an equality), and an LP (P = 0) with a free direction.
UNBOUNDED = {
    "flat_x1": QP(np.diag([1.0, 0.0]), [0.0, -1.0], [[1.0, 0.0]], [1.0]),
    "flat_x1_no_rows": QP(np.diag([1.0, 0.0]), [0.0, -1.0], None, None),
    "flat_x1_equality": QP(np.diag([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], [[1.0, 0.0, 0.0]], [1.0],
                           [[0.0, 0.0, 1.0]], [0.0]),
    "lp_free_direction": QP(np.zeros((2, 2)), [1.0, -1.0], [[1.0, 0.0], [-1.0, 0.0]], [1.0, 1.0]),
    "lp_no_rows": QP(np.zeros((2, 2)), [1.0, 0.0], None, None),
}  # fmt: skip


def _require(solver: str) -> None:
    if solver not in INSTALLED:
        pytest.skip(f"{solver} is not installed")


def _expect_exception(request: pytest.FixtureRequest, solver: str, problem: str) -> None:
    reason = solvers_base.registered()[solver].conformance_exceptions.get(problem)
    if reason is not None:
        request.applymarker(pytest.mark.xfail(strict=True, reason=reason))


def _box() -> QP:
    return QP(E2, -np.ones(2), np.vstack([E2, -E2]), np.full(4, 0.5))


def _slow_qp() -> QP:
    """A random strongly convex QP (n = 150, m = 600) needing hundreds of active-set steps."""
    rng = np.random.default_rng(0)
    n, m = 150, 600
    M = rng.standard_normal((n, n))
    return QP(M @ M.T + np.eye(n), 100 * rng.standard_normal(n),
              rng.standard_normal((m, n)), np.ones(m))  # fmt: skip


# --- time_limit and iteration caps ------------------------------------------------------


def test_every_registered_adapter_is_listed() -> None:
    assert set(NATIVE_TIME_LIMIT) == set(ITERATION_CAPS) == set(SOLVERS + EXTRA_SOLVERS)


@pytest.mark.parametrize("solver", ALL)
def test_time_limit_is_accepted(solver: str) -> None:
    _require(solver)
    adapter = get_adapter(solver)
    assert adapter.default_settings[TIME_LIMIT] == DEFAULT_TIME_LIMIT
    for limit in (5.0, 3, math.inf):
        solution = solve(_box(), solver, settings={TIME_LIMIT: limit})
        np.testing.assert_allclose(solution.x, [0.5, 0.5], atol=1e-6)


@pytest.mark.parametrize("solver", ALL)
def test_time_limit_becomes_the_native_limit(solver: str) -> None:
    _require(solver)
    adapter = get_adapter(solver)
    native = NATIVE_TIME_LIMIT[solver]
    assert adapter.time_limit_option == native
    options, limit = adapter.backend_settings({TIME_LIMIT: 2.5})
    assert limit == 2.5
    if native is None:
        assert TIME_LIMIT not in options
        return
    assert options[native] == 2.5
    assert adapter.backend_settings({TIME_LIMIT: math.inf})[0][native] == LONGEST_LIMIT
    assert adapter.backend_settings({TIME_LIMIT: 2.5, native: 7.0})[0][native] == 7.0


@pytest.mark.parametrize("solver", ALL)
def test_every_call_has_a_finite_iteration_cap(solver: str) -> None:
    _require(solver)
    defaults = get_adapter(solver).default_settings
    for key in ITERATION_CAPS[solver]:
        cap = defaults[key]
        if solver == "qpoases" and cap is None:  # 10 (n + nC) + 100 per call
            from tmpc.solvers.qpoases_binding import max_wsr

            assert max_wsr(defaults, 40, 320) == 3700
            continue
        assert isinstance(cap, int) and 0 < cap <= 10_000, (key, cap)
    if solver == "proxqp":  # outer times inner iterations: what bounds a ProxQP call
        assert defaults["max_iter"] * defaults["max_iter_in"] <= 20_000


@pytest.mark.parametrize("solver", [s for s, native in NATIVE_TIME_LIMIT.items() if native])
def test_a_tiny_time_limit_stops_the_backend(solver: str) -> None:
    _require(solver)
    solution = solve(_slow_qp(), solver, settings={TIME_LIMIT: 1e-7}, check=False)
    assert solution.status == STATUS_MAX_ITER, solution.raw_status
    assert "time" in str(solution.raw_status).lower(), solution.raw_status
    assert solution.x is None


@pytest.mark.parametrize("sequence", [DaqpSequence, QpoasesSequence])
def test_sequences_honour_the_time_limit(sequence) -> None:
    _require("qpoases" if sequence is QpoasesSequence else "daqp")
    qp = _slow_qp()
    stopped = sequence({TIME_LIMIT: 1e-7}).solve(qp)
    assert stopped.status == STATUS_MAX_ITER and "time" in str(stopped.raw_status).lower()
    assert sequence().solve(qp).status == "optimal"


def test_timer_expires_inside_a_running_block() -> None:
    timer = Timer(1e-6)
    assert not timer.expired()
    with timer.solve:
        time.sleep(1e-3)
        assert timer.expired()  # the block running now counts
    assert timer.expired() and not Timer().expired()


@pytest.mark.parametrize("value", [0, -1.0, "10", None, True, float("nan")])
def test_a_bad_time_limit_raises_config_error(value) -> None:
    with pytest.raises(ConfigError, match="time_limit"):
        solve(_box(), "daqp", settings={TIME_LIMIT: value})


# --- unknown settings keys ----------------------------------------------------------------


@pytest.mark.parametrize("solver", ALL)
def test_unknown_key_raises_config_error(solver: str) -> None:
    _require(solver)
    with pytest.raises(ConfigError) as raised:
        solve(_box(), solver, settings={"max_iterations_typo": 5})
    message = str(raised.value)
    assert "'max_iterations_typo'" in message and solver in message
    for key in get_adapter(solver).default_settings:
        assert key in message  # the accepted keys are listed
    assert "maintainers" not in message


@pytest.mark.parametrize("solver", sorted(BACKEND_OPTION))
def test_backend_options_pass_through(solver: str) -> None:
    _require(solver)
    key, value = BACKEND_OPTION[solver]
    assert key not in get_adapter(solver).default_settings
    solution = solve(_box(), solver, settings={key: value})
    np.testing.assert_allclose(solution.x, [0.5, 0.5], atol=1e-6)


def test_unknown_key_names_the_closest_and_every_unknown_key() -> None:
    with pytest.raises(ConfigError, match=r"'maxiter' \(did you mean 'max_iter'\?\)"):
        solve(_box(), "piqp", settings={"maxiter": 5})
    with pytest.raises(ConfigError, match=r"settings 'a', 'b'"):
        solve(_box(), "daqp", settings={"b": 1, "a": 2})


@pytest.mark.parametrize("sequence", [DaqpSequence, QpoasesSequence])
def test_sequences_reject_unknown_keys(sequence) -> None:
    _require("qpoases" if sequence is QpoasesSequence else "daqp")
    with pytest.raises(ConfigError, match=r"unknown \w+ setting 'bogus'"):
        sequence({"bogus": 1})


# --- infeasible and unbounded QPs ---------------------------------------------------------


@pytest.mark.parametrize("problem", sorted(INFEASIBLE))
@pytest.mark.parametrize("solver", ALL)
def test_infeasible_qp_raises_infeasible(solver: str, problem: str, request) -> None:
    _require(solver)
    _expect_exception(request, solver, problem)
    with pytest.raises(InfeasibleProblemError, match="infeasible"):
        solve(INFEASIBLE[problem], solver)


@pytest.mark.parametrize("problem", sorted(UNBOUNDED))
@pytest.mark.parametrize("solver", ALL)
def test_unbounded_qp_raises_unbounded(solver: str, problem: str, request) -> None:
    _require(solver)
    _expect_exception(request, solver, problem)
    with pytest.raises(UnboundedProblemError, match="unbounded"):
        solve(UNBOUNDED[problem], solver)


def test_daqp_inconsistent_equalities_are_infeasible() -> None:
    qp = INFEASIBLE["inconsistent_equalities"]
    solution = solve(qp, "daqp", check=False)
    assert solution.status == STATUS_INFEASIBLE
    assert str(solution.raw_status).startswith("-6")  # DAQP's own flag, then the diagnosis
    assert "diagnosed infeasible" in str(solution.raw_status)
    assert DaqpSequence().solve(qp).status == STATUS_INFEASIBLE
    with pytest.raises(InfeasibleProblemError):
        solve(qp, "daqp")


@pytest.mark.parametrize("problem", ["lp_free_direction", "lp_no_rows", "flat_x1_no_rows"])
def test_qpoases_unbounded_is_unbounded(problem: str) -> None:
    _require("qpoases")
    qp = UNBOUNDED[problem]
    assert solve(qp, "qpoases", check=False).status == STATUS_UNBOUNDED
    assert QpoasesSequence().solve(qp).status == STATUS_UNBOUNDED
    with pytest.raises(UnboundedProblemError):
        solve(qp, "qpoases")


# --- the infeasible Crazyflie QP of the ProxQP hang ---------------------------------------

HANG_CASE = """
import json, sys
import numpy as np
import tmpc
from tmpc.solvers import WarmStart, solve

solver = sys.argv[1]
robot = tmpc.load_robot("crazyflie")
# sampled θ × 5 (first of 20, seed 0): infeasible, and ProxQP's dense backend
# ran 819 084 iterations (166 s) on it before its inner loops were capped
qp = robot.qp.instantiate(robot.sample(20, seed=0)[0] * 5.0)
nominal = solve(robot.qp.instantiate(np.zeros(robot.qp.n_params)), "daqp")
backends = ("dense", "sparse") if solver == "proxqp" else ("",)
report = {}
for backend in backends:
    settings = {"backend": backend} if backend else {}
    for warm in (None, WarmStart(x=nominal.x, y=nominal.y)):
        try:
            solve(qp, solver, warm, settings)
            outcome = "answered"
        except tmpc.TmpcError as error:
            outcome = type(error).__name__
        report[f"{backend or solver} {'warm' if warm else 'cold'}"] = outcome
print(json.dumps(report))
"""


@pytest.mark.parametrize("solver", ALL)
def test_infeasible_crazyflie_qp_returns(solver: str) -> None:
    _require(solver)
    report = run_bounded(HANG_CASE, solver)
    assert set(report.values()) == {"InfeasibleProblemError"}, report
