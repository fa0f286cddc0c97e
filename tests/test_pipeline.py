"""The execution loop returns the certified optimum of the original QP, whatever the prediction."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

import tmpc.robots
from tmpc.control.loop import PipelineConfig, TransformerMPC
from tmpc.control.polishing import Polisher
from tmpc.control.reduced import ReducedPath, expand
from tmpc.control.types import Answer, Attempt, Prediction, Timing
from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.learn.predictor import KeepAllPredictor, OraclePredictor, Predictor
from tmpc.qp.certificate import PROFILES, Tolerances, certify
from tmpc.qp.program import QP
from tmpc.solvers import SOLVERS, Solution, get_adapter, solve

ROBOTS = ("upkie", "crazyflie", "atlas")
#: Relative agreement with DAQP's exact full solution required of every answer.
Z_TOLERANCE = {solver: 1e-6 for solver in SOLVERS}


class FixedPredictor(Predictor):
    """Returns preset probabilities (and no warm start) for known θ."""

    def __init__(self, table: dict[bytes, NDArray[np.float64]], n_params: int, n_rows: int):
        self.name = "fixed"
        self.n_params = n_params
        self.n_rows = n_rows
        self.threshold = 0.5
        self.table = table

    def predict(self, theta: ArrayLike) -> tuple[NDArray[np.float64], None]:
        key = np.ascontiguousarray(self.check_theta(theta), dtype=float).tobytes()
        return self.table[key], None


@cache
def reference(robot_name: str) -> tuple[object, NDArray[np.float64], list]:
    """A robot, 3 θ with non-empty active sets, and their DAQP solutions."""
    robot = tmpc.robots.load(robot_name)
    thetas, solutions = [], []
    for theta in robot.sample(60, seed=11):
        solution = solve(robot.qp.instantiate(theta), "daqp")
        assert solution.certificate is not None
        if solution.certificate.active.any():
            thetas.append(theta)
            solutions.append(solution)
        if len(thetas) == 3:
            break
    return robot, np.array(thetas), solutions


def wrong_predictions(active: NDArray[np.bool_], rng: np.random.Generator) -> dict[str, NDArray]:
    """The true set, one with an active row missing, one with extra rows, and the empty set."""
    missing = active.copy()
    missing[np.flatnonzero(active)[0]] = False
    extra = active.copy()
    extra[rng.choice(active.size, size=min(10, active.size), replace=False)] = True
    return {
        "exact": active.astype(float),
        "missing": missing.astype(float),
        "extra": extra.astype(float),
        "empty": np.zeros(active.size),
    }


def assert_same_optimum(result, expected, solver: str) -> None:
    assert result.certificate.optimal
    scale = max(1.0, float(np.max(np.abs(expected.x))))
    assert np.max(np.abs(result.x - expected.x)) <= Z_TOLERANCE[solver] * scale


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("solver", SOLVERS)
def test_exact_whatever_the_prediction(robot_name: str, solver: str) -> None:
    robot, thetas, solutions = reference(robot_name)
    rng = np.random.default_rng(0)
    cases = [wrong_predictions(s.certificate.active, rng) for s in solutions]
    for case in ("exact", "missing", "extra", "empty"):
        table = {
            np.ascontiguousarray(theta).tobytes(): cases[i][case] for i, theta in enumerate(thetas)
        }
        predictor = FixedPredictor(table, robot.qp.n_params, robot.qp.m)
        pipeline = TransformerMPC(robot.qp, predictor, solver)
        for theta, expected in zip(thetas, solutions, strict=True):
            result = pipeline.solve(theta)
            assert_same_optimum(result, expected, solver)
            if case == "exact":
                assert result.path == "reduced"
            if case in ("missing", "empty"):
                assert result.path in ("repaired", "full")
            assert result.timing.total > 0


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_repair_adds_back_only_violated_rows(robot_name: str) -> None:
    robot, thetas, solutions = reference(robot_name)
    theta, expected = thetas[0], solutions[0]
    table = {np.ascontiguousarray(theta).tobytes(): np.zeros(robot.qp.m)}
    predictor = FixedPredictor(table, robot.qp.n_params, robot.qp.m)
    config = PipelineConfig(max_repair_rounds=20)
    result = TransformerMPC(robot.qp, predictor, config=config).solve(theta)
    assert result.path == "repaired"
    assert result.rounds >= 1
    assert not result.predicted.any()
    assert result.kept.sum() < robot.qp.m
    assert_same_optimum(result, expected, "daqp")


def test_no_repair_rounds_goes_to_the_full_qp() -> None:
    robot, thetas, solutions = reference("crazyflie")
    table = {np.ascontiguousarray(thetas[0]).tobytes(): np.zeros(robot.qp.m)}
    predictor = FixedPredictor(table, robot.qp.n_params, robot.qp.m)
    pipeline = TransformerMPC(robot.qp, predictor, config=PipelineConfig(max_repair_rounds=0))
    result = pipeline.solve(thetas[0])
    assert result.path == "full"
    assert result.kept.all()
    assert_same_optimum(result, solutions[0], "daqp")


def test_oracle_and_keep_all_predictors() -> None:
    robot, thetas, solutions = reference("upkie")
    active = np.array([s.certificate.active for s in solutions])
    oracle = TransformerMPC(robot.qp, OraclePredictor(thetas, active))
    keep_all = TransformerMPC(robot.qp, KeepAllPredictor(robot.qp.n_params, robot.qp.m))
    for theta, expected in zip(thetas, solutions, strict=True):
        result = oracle.solve(theta)
        assert result.path == "reduced"
        assert result.rows_kept == int(expected.certificate.active.sum())
        assert_same_optimum(result, expected, "daqp")
        assert keep_all.solve(theta).rows_kept == robot.qp.m


def test_duals_are_in_original_row_order() -> None:
    robot, thetas, solutions = reference("atlas")
    active = np.array([s.certificate.active for s in solutions])
    result = TransformerMPC(robot.qp, OraclePredictor(thetas, active)).solve(thetas[0])
    assert result.y.shape == (robot.qp.m,)
    assert np.all(result.y[~result.kept] == 0)
    np.testing.assert_allclose(result.y, solutions[0].y, atol=1e-6)


def test_bad_inputs_are_rejected() -> None:
    robot, thetas, _ = reference("upkie")
    pipeline = TransformerMPC(robot.qp, KeepAllPredictor(robot.qp.n_params, robot.qp.m))
    with pytest.raises(InvalidParameterError, match="shape"):
        pipeline.solve(thetas[0][:-1])
    bad = thetas[0].copy()
    bad[0] = np.nan
    with pytest.raises(InvalidParameterError, match="NaN"):
        pipeline.solve(bad)
    other = tmpc.robots.load("crazyflie")
    with pytest.raises(ConfigError, match="another robot"):
        TransformerMPC(other.qp, KeepAllPredictor(robot.qp.n_params, robot.qp.m))
    with pytest.raises(ConfigError):
        PipelineConfig(max_repair_rounds=-1)


def fixed_pipeline(robot: Any, thetas: NDArray, guesses: list, **config: Any) -> TransformerMPC:
    """A pipeline whose predictor returns ``guesses[i]`` (probabilities) for ``thetas[i]``."""
    table = {np.ascontiguousarray(t).tobytes(): g for t, g in zip(thetas, guesses, strict=True)}
    predictor = FixedPredictor(table, robot.qp.n_params, robot.qp.m)
    return TransformerMPC(robot.qp, predictor, config=PipelineConfig(**config))


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_analytic_path_answers_any_set_without_warm_up(robot_name: str) -> None:
    """Nothing is precomputed per set: the true set is answered at once; a wrong set is
    answered only after a repair round, else the reduced path takes over."""
    robot, thetas, solutions = reference(robot_name)
    rng = np.random.default_rng(1)
    cases = [wrong_predictions(s.certificate.active, rng) for s in solutions]
    for case in ("exact", "missing", "extra", "empty"):
        for rounds in (0, 2):
            guesses = [c[case] for c in cases]
            pipeline = fixed_pipeline(robot, thetas, guesses, analytic=True,
                                      max_repair_rounds=rounds)  # fmt: skip
            for theta, expected, guess in zip(thetas, solutions, guesses, strict=True):
                result = pipeline.solve(theta)
                assert_same_optimum(result, expected, "daqp")
                if case == "exact":  # the right set: analytic, no repair, never the QP built
                    assert result.path == "analytic" and result.rounds == 0
                    np.testing.assert_array_equal(result.kept, guess >= 0.5)
                    assert result.timing.build == 0 and result.timing.verify == 0
                elif result.path == "analytic":  # a wrong set needs a repair round
                    assert 1 <= result.rounds <= rounds
                    assert not np.array_equal(result.kept, guess >= 0.5)
                else:
                    assert result.timing.build > 0  # the QP built for the reduced path
                if result.path == "analytic":
                    assert result.certificate.exact and result.timing.solve > 0
                    assert result.certificate.tolerances == PROFILES["default"]


def test_kkt_cache_size_is_accepted_and_unused() -> None:
    assert PipelineConfig(kkt_cache_size=0).kkt_cache_size == 0  # accepted, unused
    with pytest.raises(ConfigError, match="kkt_cache_size"):
        PipelineConfig(kkt_cache_size=-1)


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_kernel_answer_equals_building_and_certifying(robot_name: str) -> None:
    """Without repair rounds, the kernel answers a set exactly when the KKT point of the
    built QP on that set certifies at ``exact``, with the same point and residuals."""
    from tmpc.qp.analytic import AnalyticSolver

    robot, thetas, solutions = reference(robot_name)
    analytic = AnalyticSolver(robot.qp, max_rounds=0)
    assert analytic.kernel is not None
    rng = np.random.default_rng(3)
    for theta, solution in zip(thetas, solutions, strict=True):
        for guess in wrong_predictions(solution.certificate.active, rng).values():
            active = guess >= 0.5
            qp = robot.qp.instantiate(theta)
            expected = analytic.solve(theta, active, qp)  # a factorisation of the KKT matrix
            found = analytic.certified(theta, active, PROFILES["default"])
            reference_certificate = None
            if expected is not None:
                reference_certificate = certify(qp, expected[0], expected[1], "default")
            if isinstance(found, int):
                assert found < 0
                assert reference_certificate is None or not reference_certificate.exact
                continue
            assert reference_certificate is not None and reference_certificate.exact
            z, y, working, rounds, certificate = found
            assert rounds == 0 and np.array_equal(working, active)
            scale = max(1.0, float(np.abs(expected[0]).max()))
            np.testing.assert_allclose(z, expected[0], rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_allclose(y, expected[1], rtol=1e-9, atol=1e-9 * scale)
            assert certificate.optimal == reference_certificate.optimal
            for name in ("primal_residual", "dual_residual", "duality_gap", "complementarity"):
                assert getattr(certificate, name) == pytest.approx(
                    getattr(reference_certificate, name), rel=1e-6, abs=1e-9
                )


def test_kernel_rejects_ill_shaped_and_non_finite_theta() -> None:
    from tmpc.qp.analytic import AnalyticSolver

    robot, thetas, solutions = reference("upkie")
    analytic = AnalyticSolver(robot.qp)
    active = solutions[0].certificate.active
    theta = thetas[0].copy()
    theta[0] = np.nan
    with pytest.raises(InvalidParameterError, match="NaN or infinite"):
        analytic.certified(theta, active, PROFILES["default"])
    with pytest.raises(InvalidParameterError, match="shape"):
        analytic.certified(thetas[0][:-1], active, PROFILES["default"])
    pipeline = TransformerMPC(
        robot.qp,
        KeepAllPredictor(robot.qp.n_params, robot.qp.m),
        config=PipelineConfig(analytic=True),
    )
    with pytest.raises(InvalidParameterError, match="NaN"):
        pipeline.solve(theta)


@pytest.mark.parametrize("hot", [False, True])
def test_a_failed_kernel_call_continues_as_before(monkeypatch, hot: bool) -> None:
    """A negative kernel code: the QP is built and the reduced (or hot full) path answers."""
    from tmpc.qp.analytic import AnalyticSolver
    from tmpc.qp.range_space import Failure

    robot, thetas, solutions = reference("crazyflie")
    guesses = [s.certificate.active.astype(float) for s in solutions]
    pipeline = fixed_pipeline(robot, thetas, guesses, analytic=True, hot_fallback=hot)
    calls: list[int] = []

    def failing(self: AnalyticSolver, *args: Any) -> int:
        calls.append(1)
        return int(Failure.UNCERTIFIED)

    monkeypatch.setattr(AnalyticSolver, "certified", failing)
    for theta, expected in zip(thetas, solutions, strict=True):
        result = pipeline.solve(theta)
        assert result.path == ("full" if hot else "reduced")
        assert result.timing.build > 0 and result.timing.solve > 0
        assert_same_optimum(result, expected, "daqp")
    assert len(calls) == len(thetas)


def test_analytic_path_of_a_qp_with_equality_rows() -> None:
    """The sparse form (dynamics as equalities) has no kernel: a direct KKT solve answers."""
    from tmpc.robots.sparse_form import sparse_form

    robot = reference("upkie")[0]
    sparse = sparse_form(robot).qp
    thetas = robot.sample(3, seed=4)
    solved = [solve(sparse.instantiate(theta), "daqp") for theta in thetas]
    active = np.array([s.certificate.active for s in solved if s.certificate is not None])
    pipeline = TransformerMPC(
        sparse, OraclePredictor(thetas, active), config=PipelineConfig(analytic=True)
    )
    assert pipeline._analytic is not None and pipeline._analytic.kernel is None
    for theta, expected in zip(thetas, solved, strict=True):
        result = pipeline.solve(theta)
        assert result.path == "analytic" and result.y_eq is not None
        assert_same_optimum(result, expected, "daqp")


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("solver", ["daqp", "qpoases"])
def test_hot_fallback_is_exact_whatever_the_prediction(robot_name: str, solver: str) -> None:
    robot, thetas, solutions = reference(robot_name)
    rng = np.random.default_rng(5)
    cases = [wrong_predictions(s.certificate.active, rng) for s in solutions]
    for case in ("exact", "missing", "extra", "empty"):
        pipeline = fixed_pipeline(robot, thetas, [c[case] for c in cases], solver=solver,
                                  analytic=True, hot_fallback=True)  # fmt: skip
        for theta, expected in zip(thetas, solutions, strict=True):
            result = pipeline.solve(theta)
            assert_same_optimum(result, expected, solver)
            # a wrong guess never goes through the reduced QP: the kernel repairs it, or
            # the full QP, hot, decides
            assert result.path in ("analytic", "full")
            if result.path == "analytic":
                assert (result.rounds == 0) == (case == "exact")
            else:
                assert case != "exact" and result.timing.full > 0


def test_hot_fallback_needs_a_persistent_workspace() -> None:
    robot = reference("upkie")[0]
    predictor = KeepAllPredictor(robot.qp.n_params, robot.qp.m)
    with pytest.raises(ConfigError, match="persistent workspace"):
        TransformerMPC(robot.qp, predictor, config=PipelineConfig(solver="piqp", hot_fallback=True))


# -- the loop's stages on a QP with a known optimum ---------------------------------------------


def line_qp() -> QP:
    """min ½z² - 2z s.t. z <= 1 (row 0), -z <= 5 (row 1): z* = 1, y* = (1, 0)."""
    return QP(np.eye(1), np.array([-2.0]), np.array([[1.0], [-1.0]]), np.array([1.0, 5.0]))


def reduced_path(solver: str = "daqp", **config: Any) -> ReducedPath:
    settings = PipelineConfig(solver=solver, **config)
    adapter = get_adapter(solver)
    tolerances = PROFILES[settings.tolerances]
    polisher = Polisher(settings.polish, adapter.exact_vertex, tolerances, None)
    return ReducedPath(adapter, settings, dict(adapter.default_settings), tolerances, polisher)


def test_verify_certifies_on_every_row_or_names_the_removed_rows_to_add_back() -> None:
    path, qp = reduced_path(), line_qp()
    covering, missing = np.array([True, False]), np.array([False, True])  # z = 2 breaks row 0
    good, bad = (
        path.verify(qp, Attempt("reduced", kept, solution=path.solve_rows(qp, kept, kept, None)))
        for kept in (covering, missing)
    )
    assert good.answer is not None and good.violated is None and good.answer.certificate.optimal
    np.testing.assert_allclose(good.answer.x, [1.0], atol=1e-9)
    assert good.answer.y.shape == (2,) and good.answer.y[1] == 0  # zero on the removed row
    assert bad.answer is None and bad.violated is not None
    assert bad.violated.tolist() == [True, False]


def test_verify_gives_up_repair_when_a_kept_row_is_violated_or_there_is_no_answer() -> None:
    path, qp = reduced_path(), line_qp()
    kept = np.array([True, False])
    wrong = Solution(np.array([3.0]), np.array([0.0]), None, "optimal", "stub")  # breaks row 0
    attempt = path.verify(qp, Attempt("reduced", kept, solution=wrong))
    assert attempt.answer is None and attempt.violated is None
    failed = Solution(None, None, None, "max_iter", "stub")
    attempt = path.verify(qp, Attempt("reduced", kept, solution=failed))
    assert attempt.answer is None and attempt.violated is None


def test_repair_adds_back_the_violated_rows_and_keeps_the_bookkeeping() -> None:
    path, qp = reduced_path(max_repair_rounds=3), line_qp()
    prediction = Prediction(np.array([0.0, 1.0]), np.array([False, True]), None)
    first = path.solve(qp, prediction, timing := Timing())
    assert first.path == "reduced" and first.answer is None and first.rounds == 0
    assert timing.solve > 0 and timing.verify > 0
    repaired = path.repair(qp, first, timing)
    assert repaired.path == "repaired" and repaired.rounds == 1 and repaired.kept.all()
    assert repaired.answer is not None and repaired.answer.certificate.optimal
    assert repaired.reduced_solve_time == first.reduced_solve_time  # t_RMPC: the first solve
    assert repaired.iterations >= first.iterations
    assert not prediction.predicted[0]  # the prediction is not modified
    no_rounds = reduced_path(max_repair_rounds=0).repair(qp, first, Timing())
    assert no_rounds is first


class RecordingAdapter:
    """Records the warm start each reduced solve receives (and answers nothing)."""

    def __init__(self, uses_primal_start: bool, uses_working_set: bool) -> None:
        self.uses_primal_start, self.uses_working_set = uses_primal_start, uses_working_set
        self.warm: list[Any] = []

    def solve(self, qp: QP, warm_start: Any, settings: dict[str, Any]) -> Solution:
        self.warm.append(warm_start)
        return Solution(None, None, None, "max_iter", "stub")


@pytest.mark.parametrize("primal", [False, True])
@pytest.mark.parametrize("working_set", [False, True])
def test_starts_go_only_to_backends_that_use_them(primal: bool, working_set: bool) -> None:
    qp = QP(np.eye(1), np.array([-2.0]), np.array([[1.0], [-1.0], [2.0]]), np.ones(3))
    kept, likely, warm_x = np.array([True, False, True]), np.array([False, True, True]), np.ones(1)
    for allowed in (False, True):
        adapter = RecordingAdapter(primal, working_set)
        config = PipelineConfig(use_warm_start=allowed, use_working_set=allowed)
        polisher = Polisher(False, True, PROFILES["default"], None)
        ReducedPath(adapter, config, {}, PROFILES["default"], polisher).solve_rows(
            qp, kept, likely, warm_x
        )
        (warm,) = adapter.warm
        if not allowed or not (primal or working_set):
            assert warm is None
            continue
        assert (warm.x is warm_x) == primal
        # the working set is given in the reduced QP's row order
        assert (None if warm.active is None else warm.active.tolist()) == (
            [False, True] if working_set else None
        )


def test_polisher_makes_inexact_answers_exact_and_leaves_exact_ones_alone() -> None:
    qp = line_qp()
    loose = Tolerances(primal=1e-6, dual=1e-3, gap=1e-3, relative=0.0, active=1e-6, strong=1e-6)
    x, y = np.array([1 - 1e-4]), np.array([1.0, 2e-6])
    inexact = Answer(x, y, None, certify(qp, x, y, loose))
    timing = Timing()
    exact = Polisher(True, False, loose, None).polished(qp, inexact, timing)
    assert exact is not inexact and timing.polish > 0
    np.testing.assert_allclose(exact.x, [1.0], atol=1e-12)
    assert Polisher(True, True, loose, None).polished(qp, inexact, Timing()) is inexact
    assert Polisher(False, False, loose, None).polished(qp, inexact, Timing()) is inexact
    assert Polisher(False, False, loose, None).rescued(qp, x, y, Timing()) is None
    rescued = Polisher(True, False, loose, None).rescued(qp, x, y, Timing())
    assert rescued is not None and rescued.certificate.optimal


def test_attempt_settled_keeps_the_bookkeeping_and_expand_zero_fills() -> None:
    kept = np.array([True, False, True])
    attempt = Attempt("repaired", kept, rounds=2, iterations=7, reduced_solve_time=0.5)
    violated = np.array([False, True, False])
    settled = attempt.settled(None, violated)
    assert settled.path == "repaired" and settled.kept is kept
    assert (settled.rounds, settled.iterations, settled.reduced_solve_time) == (2, 7, 0.5)
    assert settled.answer is None and settled.violated is violated
    assert attempt.violated is None  # a new record, the old one unchanged
    np.testing.assert_array_equal(expand(np.array([1.0, 2.0]), kept, 3), [1.0, 0.0, 2.0])
    np.testing.assert_array_equal(expand(None, kept, 3), np.zeros(3))
