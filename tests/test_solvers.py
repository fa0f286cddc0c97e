"""Every solver on tiny QPs with known optima, on qpbenchmark's 62 MPC problems, and on errors.

Parametrised over the paper's seven solvers and the installed extras. A
problem listed in its adapter's ``conformance_exceptions`` is expected to fail
(a recorded xfail, not a strict one: a newer solver release that solves it shows as XPASS in
the summary instead of failing the suite). The template
``SolverAdapter.solve`` is tested on scripted adapters.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from typing import Any, ClassVar

import numpy as np
import pytest

from tmpc.errors import (
    ConfigError,
    DataNotFoundError,
    InfeasibleProblemError,
    InvalidProblemError,
    SolverFailedError,
    SolverNotAvailableError,
    UnboundedProblemError,
)
from tmpc.qp.certificate import Tolerances
from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_INFEASIBLE, STATUS_OPTIMAL
from tmpc.solvers import (
    CERTIFY_TOLERANCES,
    CONFORMANCE_EXCEPTIONS,
    EXTRA_SOLVERS,
    SOLVERS,
    WarmStart,
    available_solvers,
    get_adapter,
    solve,
)
from tmpc.solvers import base as solvers_base
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer
from tmpc.solvers.support import limits_form

INSTALLED = available_solvers()
ALL = [s for s in SOLVERS + EXTRA_SOLVERS if s in INSTALLED or s in SOLVERS]

#: Where each backend's solve call lives, to make it crash.
BACKEND_CALLS = {
    "cvxopt": ("cvxopt.solvers", "qp"),
    "daqp": ("daqp", "solve"),
    "ecos": ("ecos", "solve"),
    "highs": ("highspy", "Highs"),
    "piqp": ("piqp", "DenseSolver"),
    "proxqp": ("proxsuite", "proxqp.dense.QP"),
    "qpoases": ("tmpc.solvers.qpoases_", "load_extension"),
    "osqp": ("osqp", "OSQP"),
    "clarabel": ("clarabel", "DefaultSolver"),
    "quadprog": ("quadprog", "solve_qp"),
}
#: Interior-point solvers stop short of a weakly active row: x is off by ~√gap there.
WEAK_ROW_ATOL = 1e-3


def _require(solver: str) -> None:
    if solver not in INSTALLED:
        pytest.skip(f"{solver} is not installed or its adapter is not written yet")


def _expect_exception(request: pytest.FixtureRequest, solver: str, problem: str) -> None:
    reason = solvers_base.registered()[solver].conformance_exceptions.get(problem)
    if reason is not None:
        request.applymarker(pytest.mark.xfail(strict=False, reason=reason))


def test_paper_solvers_are_seven_and_have_a_tolerance() -> None:
    assert SOLVERS == ("cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases")
    adapters = solvers_base.registered()
    assert set(SOLVERS + EXTRA_SOLVERS) <= set(adapters)
    for name in SOLVERS + EXTRA_SOLVERS:
        assert isinstance(adapters[name].certify_tolerances, Tolerances)
        assert CERTIFY_TOLERANCES[name] is adapters[name].certify_tolerances
        for problem, reason in adapters[name].conformance_exceptions.items():
            assert CONFORMANCE_EXCEPTIONS[name, problem] == reason
    assert {solver for solver, _ in CONFORMANCE_EXCEPTIONS} <= set(SOLVERS + EXTRA_SOLVERS)


@pytest.mark.parametrize("solver", SOLVERS + EXTRA_SOLVERS)
def test_capability_facts_agree(solver) -> None:
    cls = solvers_base.registered()[solver]
    assert cls.persistent_workspace == (cls.sequence is not SolverAdapter.sequence)
    if cls.exact_hot:  # an exact workspace answer needs a workspace and an exact method
        assert cls.persistent_workspace and cls.exact_vertex


@pytest.mark.parametrize("solver", ALL)
def test_named_fixture_optimum(solver, named_qp, request) -> None:
    _require(solver)
    _expect_exception(request, solver, named_qp.name)
    solution = solve(named_qp.qp, solver)  # raises unless certified
    atol = WEAK_ROW_ATOL if named_qp.name == "degenerate" else 1e-5
    np.testing.assert_allclose(solution.x, named_qp.x, atol=atol)
    np.testing.assert_allclose(solution.y, named_qp.y, atol=atol)
    if named_qp.y_eq is not None:
        np.testing.assert_allclose(solution.y_eq, named_qp.y_eq, atol=atol)
    assert abs(named_qp.qp.objective(solution.x) - named_qp.qp.objective(named_qp.x)) <= 1e-6
    assert solution.solver == solver and solution.setup_time >= 0 and solution.solve_time > 0


def _conformance_names() -> list[str]:
    from tmpc.qp.qpbenchmark import problem_names

    try:
        return problem_names()
    except DataNotFoundError:
        return []


CONFORMANCE = _conformance_names()


@pytest.mark.skipif(not CONFORMANCE, reason="qpbenchmark MPC data not found (TMPC_DATA_DIR)")
@pytest.mark.parametrize("problem", CONFORMANCE)
@pytest.mark.parametrize("solver", ALL)
def test_conformance(solver, problem, request) -> None:
    from tmpc.qp.qpbenchmark import load_problem

    _require(solver)
    _expect_exception(request, solver, problem)
    qp = load_problem(problem)
    solution = solve(qp, solver, check=False)
    assert solution.optimal, (solution.status, solution.raw_status)
    assert solution.certificate is not None and solution.certificate.optimal


@pytest.mark.parametrize("solver", ALL)
def test_infeasible_raises(solver, infeasible_qp) -> None:
    _require(solver)
    with pytest.raises(InfeasibleProblemError, match="infeasible"):
        solve(infeasible_qp, solver)
    assert solve(infeasible_qp, solver, check=False).status == "infeasible"


@pytest.mark.parametrize("solver", ALL)
def test_infeasible_general_rows_raise(solver) -> None:
    # x0 + x1 <= -1 with x >= 0: no two rows of the same constraint cross
    qp = QP(np.eye(2), np.zeros(2), np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]),
            np.array([-1.0, 0.0, 0.0]))  # fmt: skip
    _require(solver)
    with pytest.raises(InfeasibleProblemError):
        solve(qp, solver)


@pytest.mark.parametrize("solver", ALL)
def test_unbounded_raises(solver, unbounded_qp) -> None:
    _require(solver)
    with pytest.raises(UnboundedProblemError, match="unbounded"):
        solve(unbounded_qp, solver)


def test_unknown_solver() -> None:
    qp = QP(np.eye(1), np.zeros(1), np.zeros((0, 1)), np.zeros(0))
    with pytest.raises(SolverNotAvailableError, match="unknown solver 'gurobi'"):
        solve(qp, "gurobi")


def test_uninstalled_solver(monkeypatch) -> None:
    cls = solvers_base.registered()["ecos"]
    monkeypatch.setattr(cls, "module", "ecos_is_not_installed_here")
    monkeypatch.setattr(solvers_base, "_INSTANCES", {})
    qp = QP(np.eye(1), np.zeros(1), np.zeros((0, 1)), np.zeros(0))
    with pytest.raises(SolverNotAvailableError, match="pip install ecos"):
        solve(qp, "ecos")
    assert "ecos" not in available_solvers()


def _crash(*args, **kwargs):
    raise RuntimeError("segfault simulated by the test")


@pytest.mark.parametrize("solver", ALL)
def test_backend_crash_raises_solver_failed(solver, monkeypatch, named_qps) -> None:
    _require(solver)
    qp = named_qps["box"].qp
    get_adapter(solver)  # built before the backend breaks
    module, path = BACKEND_CALLS[solver]
    owner = importlib.import_module(module)
    *parents, attribute = path.split(".")
    for parent in parents:
        owner = getattr(owner, parent)
    monkeypatch.setattr(owner, attribute, _crash)
    with pytest.raises(SolverFailedError, match="segfault simulated"):
        solve(qp, solver)
    failed = solve(qp, solver, check=False)
    assert failed.status == "failed" and "segfault simulated" in str(failed.raw_status)


@pytest.mark.parametrize("solver", ALL)
def test_warm_start_flag_is_truthful(solver, named_qps) -> None:
    _require(solver)
    named_qp = named_qps["two_sided_rows"]
    adapter = get_adapter(solver)
    primal = WarmStart(x=named_qp.x)
    solution = solve(named_qp.qp, solver, primal)
    assert solution.warm_start_used == adapter.uses_primal_start
    cold = solve(named_qp.qp, solver)
    assert not cold.warm_start_used
    np.testing.assert_allclose(solution.x, named_qp.x, atol=1e-5)


@pytest.mark.parametrize(
    ("solver", "settings"),
    [
        ("piqp", {"backend": "sparse"}),
        ("proxqp", {"backend": "sparse"}),
        ("highs", {"form": "one_sided"}),
        ("piqp", {"form": "one_sided"}),
        ("proxqp", {"form": "one_sided"}),
        ("osqp", {"form": "one_sided"}),
    ],
)
def test_alternative_forms_and_backends(solver, settings, named_qp) -> None:
    _require(solver)
    solution = solve(named_qp.qp, solver, settings=settings)
    atol = WEAK_ROW_ATOL if named_qp.name == "degenerate" else 1e-5
    np.testing.assert_allclose(solution.x, named_qp.x, atol=atol)
    np.testing.assert_allclose(solution.y, named_qp.y, atol=atol)


@pytest.mark.parametrize("solver", ["cvxopt", "proxqp", "osqp", "qpoases"])
def test_primal_dual_warm_start_is_consumed(solver, named_qps) -> None:
    _require(solver)
    item = named_qps["equality"]
    for settings in ({}, {"backend": "sparse"}) if solver == "proxqp" else ({},):
        warm = solve(item.qp, solver, WarmStart(x=item.x, y=item.y), settings=settings)
        assert warm.warm_start_used
        np.testing.assert_allclose(warm.x, item.x, atol=1e-6)


def test_daqp_true_working_set_saves_iterations(named_qp) -> None:
    """With the optimal active set as initial working set DAQP iterates less (counted)."""
    active = named_qp.active
    if not named_qp.independent or not active.any():
        pytest.skip("needs a non-empty, independent active set")
    cold = solve(named_qp.qp, "daqp")
    warm = solve(named_qp.qp, "daqp", WarmStart(active=active))
    assert warm.warm_start_used
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, named_qp.x, atol=1e-9)


@pytest.mark.skipif(not CONFORMANCE, reason="qpbenchmark MPC data not found (TMPC_DATA_DIR)")
@pytest.mark.parametrize("problem", ["LIPMWALK0", "LIPMWALK5", "WHLIPBAL0", "WHLIPBAL1"])
def test_daqp_true_working_set_on_mpc(problem) -> None:
    from tmpc.qp.qpbenchmark import load_problem

    qp = load_problem(problem)
    cold = solve(qp, "daqp")
    assert cold.certificate is not None
    warm = solve(qp, "daqp", WarmStart(active=cold.certificate.active))
    assert warm.warm_start_used and warm.iterations < cold.iterations


def test_highs_hot_start_saves_iterations() -> None:
    """HiGHS consumes (x, working set) as a hot start when the model has rows (counted)."""
    _require("highs")
    rng = np.random.default_rng(0)
    n = 30
    M = rng.standard_normal((n, n))
    C = rng.standard_normal((10, n))
    G = np.vstack([C, -C, np.eye(n), -np.eye(n)])
    h = np.concatenate([np.ones(20), np.full(2 * n, 0.5)])
    qp = QP(M @ M.T + np.eye(n), 20 * rng.standard_normal(n), G, h,
            rng.standard_normal((3, n)), np.zeros(3))  # fmt: skip
    reference = solve(qp, "daqp")
    assert reference.certificate is not None
    cold = solve(qp, "highs")
    warm = solve(qp, "highs", WarmStart(x=reference.x, active=reference.certificate.active))
    assert warm.warm_start_used and warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, reference.x, atol=1e-7)


def test_warm_start_is_validated() -> None:
    qp = QP(np.eye(2), np.zeros(2), np.eye(2), np.ones(2))
    with pytest.raises(ValueError, match=r"warm_start.x has shape \(3,\)"):
        solve(qp, "daqp", WarmStart(x=np.zeros(3)))
    with pytest.raises(ValueError, match="boolean mask"):
        solve(qp, "daqp", WarmStart(active=np.array([1, 0])))


def test_settings_override_defaults() -> None:
    qp = QP(np.eye(2), -np.ones(2), np.eye(2), np.full(2, 0.5))
    loose = solve(qp, "osqp", settings={"eps_abs": 1e-3, "eps_rel": 1e-3, "polishing": False},
                  check=False)  # fmt: skip
    assert loose.status in ("optimal", "uncertified")
    with pytest.raises(ValueError, match="form="):
        solve(qp, "highs", settings={"form": "three_sided"})


def test_backends_are_silent() -> None:
    """HiGHS's banner (first instance of a process) and OSQP's polishing note stay quiet."""
    script = (
        "import numpy as np\n"
        "from tmpc.qp.program import QP\n"
        "from tmpc.solvers import solve, available_solvers\n"
        "qp = QP(np.eye(2), -np.ones(2), np.eye(2), np.full(2, 5.0))\n"  # no active row
        "for name in available_solvers():\n"
        "    solve(qp, name)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout == ""
    assert result.stderr == ""


# --- the template SolverAdapter.solve, on scripted adapters --------------------------------


class _Scripted(SolverAdapter):
    """Answers what it is told; records the settings and warm start it was given."""

    name = "scripted"
    module = "numpy"
    install_hint = "pip install numpy"
    default_settings: ClassVar[dict[str, Any]] = {"tol": 1e-9, "form": "two_sided"}

    def __init__(self, answer: RawAnswer | None = None) -> None:
        self.answer = answer
        self.seen: tuple[WarmStart | None, Settings] | None = None
        self.timer: Timer | None = None

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        self.seen, self.timer = (warm, settings), timer
        with timer.setup:
            limits_form(qp, settings["form"])  # crossed limits raise
        with timer.solve:
            answer = self.answer or RawAnswer(STATUS_OPTIMAL, "ok", 3, x=np.zeros(qp.n))
        return answer


class _Trusted(_Scripted):
    detects_infeasibility = True


def test_template_merges_settings_times_and_names(named_qps) -> None:
    adapter = _Scripted()
    qp = named_qps["box"].qp
    warm = WarmStart(x=np.zeros(qp.n))
    solution = adapter.solve(qp, warm, {"tol": 1e-6})
    assert adapter.seen == (warm, {"tol": 1e-6, "form": "two_sided"})
    assert solution.solver == "scripted" and solution.status == STATUS_OPTIMAL
    assert solution.iterations == 3 and solution.raw_status == "ok"
    assert solution.setup_time > 0 and solution.solve_time > 0
    with pytest.raises(InvalidProblemError, match=r"warm_start\.x has shape"):
        solve(qp, "daqp", warm_start=WarmStart(x=np.zeros(qp.n + 1)))


def test_template_checks_settings_and_hands_the_time_limit_to_the_timer(named_qps) -> None:
    adapter, qp = _Scripted(), named_qps["box"].qp
    assert adapter.default_settings == {"tol": 1e-9, "form": "two_sided", "time_limit": 10.0}
    adapter.solve(qp, None, {"time_limit": 2.0})
    assert adapter.seen is not None and "time_limit" not in adapter.seen[1]  # no native limit
    assert adapter.timer is not None and adapter.timer.time_limit == 2.0
    with pytest.raises(ConfigError, match=r"unknown scripted setting 'tole' \(did you mean 'tol'"):
        adapter.solve(qp, None, {"tole": 1e-6})


def test_template_keeps_answers_of_optimal_solves_only(named_qps) -> None:
    qp = named_qps["box"].qp
    answer = RawAnswer(STATUS_FAILED, "numerical trouble", 7, x=np.zeros(qp.n), y=np.zeros(qp.m))
    solution = _Trusted(answer).solve(qp, None, {})
    assert solution.status == STATUS_FAILED and solution.iterations == 7
    assert solution.x is None and solution.y is None and solution.y_eq is None


def test_template_diagnoses_failures_unless_the_backend_detects_infeasibility() -> None:
    # G x <= h without crossed limits of one constraint: x0 + x1 <= -1 with x >= 0
    qp = QP(np.eye(2), np.zeros(2), np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]),
            np.array([-1.0, 0.0, 0.0]))  # fmt: skip
    failed = RawAnswer(STATUS_FAILED, "numerical trouble")
    diagnosed = _Scripted(failed).solve(qp, None, {})
    assert diagnosed.status == STATUS_INFEASIBLE
    assert diagnosed.raw_status == "numerical trouble; diagnosed infeasible by a linear program"
    failed = RawAnswer(STATUS_FAILED, "numerical trouble")
    assert _Trusted(failed).solve(qp, None, {}).status == STATUS_FAILED


def test_template_answers_crossed_limits_infeasible(infeasible_qp) -> None:
    adapter = _Scripted()
    solution = adapter.solve(infeasible_qp, None, {})
    assert solution.status == STATUS_INFEASIBLE and solution.iterations == 0
    assert "lower limit above upper limit" in str(solution.raw_status)
    assert solution.x is None and solution.setup_time > 0 and solution.solve_time == 0


def test_class_keywords_set_the_facts_and_their_defaults() -> None:
    class Keyworded(_Scripted, name="keyworded", module="numpy", consumes=("y", "active")):
        pass

    class Extra(SolverAdapter, name="extra_backend", in_extras=True, exact_vertex=True):
        def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> Any:
            raise AssertionError("never called")

    assert (Keyworded.name, Keyworded.module) == ("keyworded", "numpy")
    flags = (Keyworded.uses_primal_start, Keyworded.uses_dual_start, Keyworded.uses_working_set)
    assert flags == (False, True, True)
    assert Keyworded.install_hint == _Scripted.install_hint  # inherited, not a default
    assert Extra.module == "extra_backend" and Extra.exact_vertex and not Extra.uses_dual_start
    assert Extra.install_hint == "pip install extra_backend (or pip install 'tmpc[extras]')"
    with pytest.raises(ConfigError, match=r"unknown class keyword.*exact_vertx"):

        class Misspelt(_Scripted, exact_vertx=True):
            pass

    with pytest.raises(ConfigError, match=r"consumes='z'"):

        class Unknown(_Scripted, consumes=("x", "z")):
            pass


@pytest.mark.parametrize("solver", ["cvxopt", "osqp"])
def test_sequence_needs_a_persistent_workspace(solver) -> None:
    _require(solver)
    adapter = get_adapter(solver)
    assert not adapter.persistent_workspace
    with pytest.raises(SolverNotAvailableError, match="no persistent workspace"):
        adapter.sequence()
