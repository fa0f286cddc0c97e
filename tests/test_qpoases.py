"""qpOASES through tmpc's own binding: known optima, conformance, warm and hot starts."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tmpc.errors import ConfigError, DataNotFoundError, SolverNotAvailableError
from tmpc.qp.certificate import certify
from tmpc.qp.program import QP
from tmpc.qp.qpbenchmark import load_problem, problem_names
from tmpc.qp.solution import Solution, WarmStart
from tmpc.solvers import base
from tmpc.solvers.base import get_adapter
from tmpc.solvers.qpoases_ import QpoasesAdapter, QpoasesSequence
from tmpc.solvers.qpoases_binding import hotstart_limits, load_extension, to_qpoases

TOL = QpoasesAdapter.certify_tolerances


def settings(**overrides: Any) -> dict[str, Any]:
    return {**QpoasesAdapter.default_settings, **overrides}


def solve(qp: QP, warm_start: WarmStart | None = None, **overrides: Any) -> Solution:
    return QpoasesAdapter().solve(qp, warm_start, settings(**overrides))


def assert_certified(qp: QP, solution: Solution, tol: Any = TOL) -> None:
    assert solution.status == "optimal", solution.raw_status
    certificate = certify(qp, solution.x, solution.y, tol, y_eq=solution.y_eq)
    assert certificate.optimal, certificate.failures()


# Tiny QPs with known optima: (qp, x*, y*, y_eq*).
E2 = np.eye(2)
FIXTURES = {
    # min ½|x|² - 2x₀ + 3x₁, |x_i| <= 1: x = (1, -1), duals 1 (x₀ <= 1) and 2 (-x₁ <= 1).
    "box": (
        QP(E2, [-2.0, 3.0], np.vstack([E2, -E2]), np.ones(4)),
        [1.0, -1.0],
        [1.0, 0.0, 0.0, 2.0],
        None,
    ),
    # A scaled bound row 2 x₀ <= 1: x₀ = 0.5, stationarity x₀ - 1 + 2y = 0.
    "scaled bound": (QP(E2, [-1.0, 0.0], [[2.0, 0.0]], [1.0]), [0.5, 0.0], [0.25], None),
    # -1 <= x₀ + x₁ <= 1 as a pair of rows: the upper side binds.
    "two-sided upper": (
        QP(E2, [-1.0, -1.0], [[1.0, 1.0], [-1.0, -1.0]], [1.0, 1.0]),
        [0.5, 0.5],
        [0.5, 0.0],
        None,
    ),
    # The same limits with the lower side binding.
    "two-sided lower": (
        QP(E2, [1.0, 1.0], [[1.0, 1.0], [-1.0, -1.0]], [1.0, 1.0]),
        [-0.5, -0.5],
        [0.0, 0.5],
        None,
    ),
    # min ½|x|² s.t. x₀ + x₁ = 1, x₀ <= 0.2: x = (0.2, 0.8), y_eq = -0.8, y = 0.6.
    "equality": (
        QP(E2, [0.0, 0.0], [[1.0, 0.0]], [0.2], [[1.0, 1.0]], [1.0]),
        [0.2, 0.8],
        [0.6],
        [-0.8],
    ),
    # No rows at all: x = P⁻¹(-q).
    "unconstrained": (QP(np.diag([2.0, 4.0]), [-2.0, -4.0], None, None), [1.0, 1.0], [], None),
}


@pytest.mark.parametrize("name", FIXTURES)
def test_known_optima(name: str) -> None:
    qp, x, y, y_eq = FIXTURES[name]
    solution = solve(qp)
    assert_certified(qp, solution, "high")
    np.testing.assert_allclose(solution.x, x, atol=1e-9)
    np.testing.assert_allclose(solution.y, y, atol=1e-9)  # qpOASES' dual sign mapped right
    if y_eq is not None:
        np.testing.assert_allclose(solution.y_eq, y_eq, atol=1e-9)
    assert not solution.warm_start_used


@pytest.mark.parametrize("name", FIXTURES)
def test_known_optima_from_their_working_set(name: str) -> None:
    # Regression: qpOASES' identity-Hessian path failed every guessed working set
    # with an active bound under the mpc preset (the fixtures have P = I).
    qp, x, y, _ = FIXTURES[name]
    cold = solve(qp)
    warm = solve(qp, WarmStart(active=np.asarray(y) > 0))
    assert_certified(qp, warm, "high")
    np.testing.assert_allclose(warm.x, x, atol=1e-9)
    assert warm.warm_start_used, warm.raw_status
    assert warm.iterations == 0 or warm.iterations < cold.iterations


@pytest.mark.parametrize("preset", ["default", "reliable", "fast"])
def test_other_presets_and_qproblem(preset: str) -> None:
    for qp, x, _, _ in FIXTURES.values():
        for use_qproblemb in (True, False):
            solution = solve(qp, preset=preset, use_qproblemb=use_qproblemb)
            assert_certified(qp, solution)
            np.testing.assert_allclose(solution.x, x, atol=1e-8)


def test_infeasible_and_unbounded() -> None:
    box = QP(E2, np.zeros(2), [[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0])  # x₀ <= -1, x₀ >= 1
    rows = QP(E2, np.zeros(2), [[1.0, 1.0], [-1.0, -1.0]], [-1.0, -1.0])
    equal = QP(E2, np.zeros(2), [[1.0, 0.0]], [0.0], [[1.0, 0.0]], [1.0])
    for qp in (box, rows, equal):
        assert solve(qp).status == "infeasible"
    # P singular along x₁, nothing limits x₁: the mpc preset's regularised answer is
    # huge and not stationary, so the unregularised fallback reports unboundedness.
    unbounded = QP(np.diag([1.0, 0.0]), [0.0, -1.0], [[1.0, 0.0]], [1.0])
    solution = solve(unbounded)
    assert solution.status == "unbounded", solution.raw_status
    assert solve(unbounded, unregularised_fallback=False).status != "unbounded"


def test_bad_settings() -> None:
    qp = FIXTURES["box"][0]
    with pytest.raises(ConfigError, match="terminationTolerance"):
        solve(qp, terminationTol=1e-9)
    with pytest.raises(ConfigError, match="preset"):
        solve(qp, preset="turbo")


def test_missing_extension_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from tmpc.solvers import qpoases_binding

    monkeypatch.setattr(qpoases_binding, "_extension", None)
    monkeypatch.setattr(qpoases_binding, "EXTENSION", "tmpc.solvers._no_such_binding")
    monkeypatch.setattr(base, "_INSTANCES", {})
    with pytest.raises(SolverNotAvailableError, match=r"pip install -e"):
        load_extension()
    assert not QpoasesAdapter.available()
    with pytest.raises(SolverNotAvailableError, match="qpoases"):
        get_adapter("qpoases")
    with pytest.raises(SolverNotAvailableError, match="cannot be imported"):
        solve(FIXTURES["box"][0])


# --- qpbenchmark's MPC test set -------------------------------------------------------------


def _names() -> list[str]:
    try:
        return problem_names()
    except DataNotFoundError:
        return []


NAMES = _names()
needs_data = pytest.mark.skipif(not NAMES, reason="qpbenchmark MPC data not found")
_CACHE: dict[str, QP] = {}


def problem(name: str) -> QP:
    if name not in _CACHE:
        _CACHE[name] = load_problem(name)
    return _CACHE[name]


@needs_data
@pytest.mark.parametrize("name", NAMES or ["none"])
def test_conformance_cold_and_true_working_set(name: str) -> None:
    qp = problem(name)
    cold = solve(qp)
    assert_certified(qp, cold)
    active = certify(qp, cold.x, cold.y, TOL, y_eq=cold.y_eq).active
    warm = solve(qp, WarmStart(active=active))
    assert_certified(qp, warm)
    assert warm.warm_start_used
    if cold.iterations > 0:  # counted, not timed
        assert warm.iterations < cold.iterations
    full = solve(qp, WarmStart(x=cold.x, y=cold.y, active=active))
    assert_certified(qp, full)
    assert full.warm_start_used and full.iterations <= warm.iterations


@needs_data
@pytest.mark.parametrize("name", ["WHLIPBAL0", "LIPMWALK0"])
def test_mpc_preset_starts_from_an_empty_working_set(name: str) -> None:
    # Why the mpc preset is the default: qpOASES' default preset starts with every
    # bound at its lower limit and spends dozens of working-set changes leaving it.
    qp = problem(name)
    mpc, default = solve(qp), solve(qp, preset="default")
    assert_certified(qp, default)
    assert 0 < 5 * max(mpc.iterations, 1) < default.iterations
    np.testing.assert_allclose(mpc.x, default.x, atol=1e-7)


@needs_data
def test_primal_or_dual_start_alone() -> None:
    qp = problem("LIPMWALK3")
    cold = solve(qp)
    for warm_start in (WarmStart(x=cold.x), WarmStart(y=cold.y)):
        solution = solve(qp, warm_start)
        assert_certified(qp, solution)
        assert solution.warm_start_used
        assert solution.iterations < cold.iterations


@needs_data
def test_inconsistent_working_set_still_solves() -> None:
    qp = problem("LIPMWALK0")  # 32 rows on 16 variables: every row guessed active
    solution = solve(qp, WarmStart(active=np.ones(qp.m, dtype=bool)))
    assert_certified(qp, solution)
    np.testing.assert_allclose(solution.x, solve(qp).x, atol=1e-7)


@needs_data
def test_dual_start_on_a_zero_row_is_not_left_stale() -> None:
    # LIPMWALK's rows 0 and 1 are all zero (0 <= 0.0325): qpOASES never admits
    # such a row to its working set and used to return the dual start's value
    # for it, which breaks complementarity; the adapter re-solves without it.
    qp = problem("LIPMWALK0")
    assert not qp.G[0].any() and qp.h[0] > 0
    y = solve(qp).y.copy()
    y[0] = 0.1
    solution = solve(qp, WarmStart(y=y))
    assert_certified(qp, solution)
    assert solution.y[0] == 0.0
    assert "dual start" in solution.raw_status


@needs_data
@pytest.mark.parametrize("family", ["LIPMWALK", "WHLIPBAL"])
def test_hot_start_sequence_matches_cold(family: str) -> None:
    sequence = QpoasesSequence()
    qps = [problem(f"{family}{i}") for i in range(6)]  # consecutive MPC steps: same P, G
    for i, qp in enumerate(qps):
        hot = sequence.solve(qp)
        assert_certified(qp, hot)
        assert hot.warm_start_used == (i > 0)
        assert str(hot.raw_status).startswith("hotstart") == (i > 0)
        np.testing.assert_allclose(hot.x, solve(qp).x, atol=1e-7)


def test_hot_start_after_changing_q_and_h() -> None:
    rng = np.random.default_rng(3)
    n, m = 6, 10
    M = rng.standard_normal((n, n))
    G = np.vstack([rng.standard_normal((m, n)), np.eye(n), -np.eye(n)])
    P = M @ M.T + np.eye(n)
    first = QP(
        P, rng.standard_normal(n), G, np.concatenate([rng.uniform(0.1, 1, m), np.ones(2 * n)])
    )
    sequence = QpoasesSequence()
    assert_certified(first, sequence.solve(first))
    for _ in range(5):
        qp = QP.trusted(
            P,
            3 * rng.standard_normal(n),
            G,
            first.h + rng.uniform(-0.1, 0.5, first.m),
            None,
            None,
            first.rows,
        )
        hot = sequence.solve(qp)
        assert hot.warm_start_used and str(hot.raw_status).startswith("hotstart")
        assert_certified(qp, hot)
        np.testing.assert_allclose(hot.x, solve(qp).x, atol=1e-8)
        limits = hotstart_limits(to_qpoases(first), qp.h, qp.b)
        converted = to_qpoases(qp)
        for key, value in limits.items():
            np.testing.assert_array_equal(value, getattr(converted, key))
    crossed = np.full(first.m, -1.0)  # x <= -1 and x >= 1: crossed limits
    rows_only = np.concatenate([np.full(m, -5.0), np.ones(2 * n)])  # G x <= -5 in the box
    for h in (crossed, rows_only):
        assert sequence.solve(first).status == "optimal"
        infeasible = QP.trusted(P, first.q, G, h, None, None, first.rows)
        assert sequence.solve(infeasible).status == "infeasible"
    after = sequence.solve(first)  # the failed step forces a fresh init
    assert_certified(first, after)
    assert not after.warm_start_used


def test_sequence_reinitialises_when_matrices_change() -> None:
    sequence = QpoasesSequence()
    box, rows = FIXTURES["box"][0], FIXTURES["two-sided upper"][0]
    assert_certified(box, sequence.solve(box))
    solution = sequence.solve(rows)
    assert_certified(rows, solution)
    assert not solution.warm_start_used
