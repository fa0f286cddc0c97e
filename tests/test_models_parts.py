"""Metrics, thresholds, features, baselines and the fused export, with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from tmpc.errors import CheckpointError, ConfigError
from tmpc.learn.baselines import BaselineConfig, fit_baseline
from tmpc.learn.features import ProblemSpec, Standardizer, standardized_map, unconstrained_maps
from tmpc.learn.metrics import (
    active_set_metrics,
    coverage_threshold,
    warm_start_metrics,
    write_accuracy_csv,
)
from tmpc.learn.synthetic import DOUBLE_INTEGRATOR_TOKENS, double_integrator_qp

TRUE = np.array([[1, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]], dtype=bool)


def test_active_set_metrics_known_answer() -> None:
    predicted = np.array([[1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]], dtype=bool)
    m = active_set_metrics(TRUE, predicted)
    assert m["exact_accuracy"] == pytest.approx(2 / 3)
    assert m["row_accuracy"] == pytest.approx(11 / 12)
    assert m["precision"] == pytest.approx(3 / 4) and m["recall"] == 1.0
    assert m["f1"] == pytest.approx(2 * 0.75 / 1.75)
    assert m["coverage"] == 1.0
    assert m["reduction"] == pytest.approx(1 - (2 + 2 + 0) / 12)
    missed = active_set_metrics(TRUE, np.zeros_like(TRUE))
    assert missed["coverage"] == pytest.approx(1 / 3) and missed["precision"] == 0.0
    assert missed["reduction"] == 1.0
    with pytest.raises(ConfigError, match="shapes"):
        active_set_metrics(TRUE, TRUE[:2])


def test_coverage_threshold_is_the_largest_that_covers() -> None:
    p = np.array([[0.9, 0.1, 0.2, 0.0], [0.0, 0.4, 0.7, 0.0], [0.3, 0.3, 0.3, 0.3]])
    # weakest active probability per instance: 0.9, 0.4, +inf (no active row)
    assert coverage_threshold(p, TRUE, 1.0) == pytest.approx(0.4)
    assert coverage_threshold(p, TRUE, 0.6) == pytest.approx(0.9)
    tau = coverage_threshold(p, TRUE, 1.0)
    assert active_set_metrics(TRUE, p >= tau)["coverage"] == 1.0
    with pytest.raises(ConfigError):
        coverage_threshold(p, TRUE, 0.0)


def test_warm_start_metrics() -> None:
    G, h = np.array([[1.0, 0.0]]), np.array([[1.0], [1.0]])
    z = np.array([[1.0, 0.0], [0.0, 2.0]])
    m = warm_start_metrics(z * np.array([[1.5], [1.0]]), z, G, h)
    assert m["relative_error_median"] == pytest.approx(0.25)
    assert m["max_violation_mean"] == pytest.approx(0.25)
    assert m["feasible_fraction_1e-6"] == 0.5


def test_accuracy_csv_merges_by_key(tmp_path) -> None:
    path = tmp_path / "accuracy.csv"
    row = {"robot": "r", "model": "m", "threshold_kind": "0.5", "exact_accuracy": 0.1}
    write_accuracy_csv([row], path)
    write_accuracy_csv([{**row, "exact_accuracy": 0.2}, {**row, "model": "n"}], path)
    lines = path.read_text().splitlines()
    assert len(lines) == 3 and "0.2" in lines[1] and lines[2].startswith("iid,r,n,")


def test_standardizer_and_constant_columns() -> None:
    x = np.array([[1.0, 5.0], [3.0, 5.0]])
    scaler = Standardizer.fit(x)
    np.testing.assert_allclose(scaler.transform(x), [[-1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(scaler.inverse(scaler.transform(x)), x)


def test_unconstrained_maps_solve_the_unconstrained_problem() -> None:
    qp = double_integrator_qp(horizon=4)
    z_map, slack = unconstrained_maps(qp)
    theta = np.random.default_rng(0).normal(size=(5, qp.n_params))
    for t in theta:
        instance = qp.instantiate(t)
        z = z_map(t)
        np.testing.assert_allclose(instance.P @ z + instance.q, 0.0, atol=1e-10)
        np.testing.assert_allclose(slack(t), instance.h - instance.G @ z, atol=1e-10)
    scaler = Standardizer.fit(theta)
    standard = standardized_map(slack, scaler, theta)
    out = standard(scaler.transform(theta))
    np.testing.assert_allclose(out.mean(axis=0), 0.0, atol=1e-12)


def test_problem_spec_round_trip_and_errors() -> None:
    qp = double_integrator_qp(horizon=2)
    spec = ProblemSpec.from_qp("di", qp, DOUBLE_INTEGRATOR_TOKENS)
    again = ProblemSpec.from_dict(spec.to_dict())
    assert again.tokens == spec.tokens and again.row_quantity == spec.row_quantity
    np.testing.assert_array_equal(spec.token_index(), [[0, 1], [2, 3], [4, 5]])
    with pytest.raises(ConfigError, match="partition"):
        ProblemSpec.from_qp("di", qp, (("a", (0, 1)),))
    with pytest.raises(CheckpointError, match="malformed"):
        ProblemSpec.from_dict({"robot": "di"})


def test_baselines_handle_constant_rows_and_naive_predictors() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3))
    active = np.zeros((200, 4), dtype=bool)
    active[:, 0] = x[:, 0] > 0  # learnable
    active[:, 1] = True  # always active
    active[5, 3] = True  # active once
    train, val = (x[:150], active[:150]), (x[150:], active[150:])
    one = BaselineConfig(jobs=1)
    fitted = fit_baseline("lr", train, val, seed=0, config=one)
    scores = fitted.scores(val[0])
    assert np.all(scores[:, 1] == 1.0) and np.all(scores[:, 2] == 0.0)
    assert active_set_metrics(val[1][:, :1], scores[:, :1] >= 0.5)["row_accuracy"] > 0.9
    # row 3 is active once: no stratified early-stopping split, its training rate
    gb = fit_baseline("gb", train, val, seed=0, config=one)
    assert np.all(gb.scores(val[0])[:, 3] == pytest.approx(1 / 150))
    frequent = fit_baseline("most_frequent", train, val, seed=0)
    mode = np.unique(train[1], axis=0, return_counts=True)
    np.testing.assert_array_equal(frequent.constant, mode[0][np.argmax(mode[1])])
    with pytest.raises(ConfigError, match="unknown baseline"):
        fit_baseline("knn", train, val, seed=0)
