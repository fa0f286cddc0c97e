"""The execution loop returns the certified optimum of the original QP, whatever the prediction."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

import tmpc.robots
from tmpc.control.loop import PipelineConfig, TransformerMPC
from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.learn.predictor import KeepAllPredictor, OraclePredictor, Predictor
from tmpc.solvers import SOLVERS, solve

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


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_analytic_path_accepts_the_true_set_and_rejects_a_wrong_one(robot_name: str) -> None:
    robot, thetas, solutions = reference(robot_name)
    rng = np.random.default_rng(1)
    config = PipelineConfig(analytic=True)
    for case in ("exact", "missing", "extra", "empty"):
        table = {
            np.ascontiguousarray(theta).tobytes(): wrong_predictions(s.certificate.active, rng)[
                case
            ]
            for theta, s in zip(thetas, solutions, strict=True)
        }
        predictor = FixedPredictor(table, robot.qp.n_params, robot.qp.m)
        pipeline = TransformerMPC(robot.qp, predictor, config=config)
        unseen = pipeline.solve(thetas[0])  # a set never seen is not tried analytically
        assert unseen.path != "analytic"
        assert_same_optimum(unseen, solutions[0], "daqp")
        pipeline.warm_analytic([guess >= 0.5 for guess in table.values()])
        for theta, expected in zip(thetas, solutions, strict=True):
            result = pipeline.solve(theta)
            assert_same_optimum(result, expected, "daqp")
            # the analytic answer is accepted exactly when the guessed set is right
            assert (result.path == "analytic") == (case == "exact")


def test_analytic_cache_reuses_solution_maps() -> None:
    robot, thetas, solutions = reference("atlas")
    active = np.array([s.certificate.active for s in solutions])
    pipeline = TransformerMPC(
        robot.qp, OraclePredictor(thetas, active), config=PipelineConfig(analytic=True)
    )
    assert pipeline.warm_analytic(active) == len({a.tobytes() for a in active})
    for theta in thetas:
        assert pipeline.solve(theta).path == "analytic"
    assert pipeline._analytic is not None
    assert pipeline._analytic.misses == 0


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_fused_analytic_call_equals_building_and_certifying(robot_name: str) -> None:
    from tmpc.qp.analytic import AnalyticSolver
    from tmpc.qp.certificate import PROFILES, certify

    pytest.importorskip("tmpc.qp._kernels")
    robot, thetas, solutions = reference(robot_name)
    analytic = AnalyticSolver(robot.qp)
    rng = np.random.default_rng(3)
    for theta, solution in zip(thetas, solutions, strict=True):
        for guess in wrong_predictions(solution.certificate.active, rng).values():
            active = guess >= 0.5
            analytic.warm([active])
            qp = robot.qp.instantiate(theta)
            expected = analytic.solve(theta, active, qp)
            fused = analytic.certified(theta, active, PROFILES["default"])
            if expected is None:  # a singular guess has no map and no fused answer
                assert fused is None
                continue
            assert fused is not None
            z, y, q, h, certificate = fused
            np.testing.assert_allclose(z, expected[0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(y, expected[1], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(q, qp.q, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(h, qp.h, rtol=1e-12, atol=1e-12)
            reference_certificate = certify(qp, z, y, "default")
            assert certificate.optimal == reference_certificate.optimal
            for name in ("primal_residual", "dual_residual", "duality_gap", "complementarity"):
                assert getattr(certificate, name) == pytest.approx(
                    getattr(reference_certificate, name), rel=1e-6, abs=1e-9
                )


def test_fused_analytic_call_rejects_non_finite_theta() -> None:
    from tmpc.qp.analytic import AnalyticSolver
    from tmpc.qp.certificate import PROFILES

    pytest.importorskip("tmpc.qp._kernels")
    robot, thetas, solutions = reference("upkie")
    analytic = AnalyticSolver(robot.qp)
    active = solutions[0].certificate.active
    analytic.warm([active])
    theta = thetas[0].copy()
    theta[0] = np.nan
    with pytest.raises(InvalidParameterError, match="NaN or infinite"):
        analytic.certified(theta, active, PROFILES["default"])


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("solver", ["daqp", "qpoases"])
def test_hot_fallback_is_exact_whatever_the_prediction(robot_name: str, solver: str) -> None:
    robot, thetas, solutions = reference(robot_name)
    rng = np.random.default_rng(5)
    cases = [wrong_predictions(s.certificate.active, rng) for s in solutions]
    config = PipelineConfig(solver=solver, analytic=True, hot_fallback=True)
    for case in ("exact", "missing", "extra", "empty"):
        table = {
            np.ascontiguousarray(theta).tobytes(): cases[i][case] for i, theta in enumerate(thetas)
        }
        pipeline = TransformerMPC(
            robot.qp, FixedPredictor(table, robot.qp.n_params, robot.qp.m), config=config
        )
        pipeline.warm_analytic([guess >= 0.5 for guess in table.values()])
        for theta, expected in zip(thetas, solutions, strict=True):
            result = pipeline.solve(theta)
            assert_same_optimum(result, expected, solver)
            # a wrong guess never goes through the reduced QP: the full QP, hot, decides
            assert result.path == ("analytic" if case == "exact" else "full")
            assert result.timing.full > 0 or result.path == "analytic"


def test_hot_fallback_needs_a_persistent_workspace() -> None:
    robot = reference("upkie")[0]
    predictor = KeepAllPredictor(robot.qp.n_params, robot.qp.m)
    with pytest.raises(ConfigError, match="persistent workspace"):
        TransformerMPC(robot.qp, predictor, config=PipelineConfig(solver="piqp", hot_fallback=True))
