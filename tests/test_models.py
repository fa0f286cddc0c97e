"""Π^c / Π^w training, checkpoints, deployed forward and errors, on a tiny double integrator."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tmpc.errors import CheckpointError, ConfigError, DataNotFoundError, InvalidParameterError
from tmpc.learn.deploy import (
    TransformerPredictor,
    compiled_available,
    load_predictor,
    load_torch_model,
)
from tmpc.learn.synthetic import double_integrator_dataset
from tmpc.learn.training.fitting import TrainConfig
from tmpc.learn.training.settings import ModelsConfig
from tmpc.learn.training.suite import accuracy_rows, train_model
from tmpc.learn.training.training_data import TrainingData
from tmpc.learn.transformer import TransformerConfig

torch = pytest.importorskip("torch")

BACKENDS = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(
    not compiled_available(), reason="extension tmpc.learn._forward not built"))]  # fmt: skip
SMALL = TransformerConfig(d_model=16, n_heads=2, n_layers=1, d_feedforward=32, dropout=0.0)
SMALL_C = replace(SMALL, linear_skip=True, coupling=True)
FAST = TrainConfig(epochs=12, batch_size=64, patience=12)


@pytest.fixture(scope="module")
def data() -> TrainingData:
    dataset, qp, spec = double_integrator_dataset(400, seed=1, horizon=3)
    return TrainingData.build(dataset, spec=spec, qp=qp)


@pytest.fixture(scope="module")
def config() -> ModelsConfig:
    return ModelsConfig(
        classifier=SMALL_C,
        classifier_training=FAST,
        warm_start=replace(SMALL, linear_skip=True),
        warm_start_training=TrainConfig(epochs=12, batch_size=64, patience=12),
    )


@pytest.fixture(scope="module")
def models(data: TrainingData, config: ModelsConfig, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("models") / "double_integrator"
    for name in ("transformer", "warmstart", "all_inactive", "svm"):
        train_model(name, data, config, seed=0, out=folder / name, device="cpu", progress=False)
    return folder


def _meta(folder: Path) -> dict:
    return json.loads((folder / "model.json").read_text())


def test_training_lowers_the_loss(models: Path, data: TrainingData) -> None:
    for name in ("transformer", "warmstart"):  # after the linear pre-fit
        history = _meta(models / name)["history"]
        assert history["train_loss"][-1] < history["train_loss"][0]
        assert min(history["validation_loss"]) < history["validation_loss"][0]
    deep_only = ModelsConfig(classifier=replace(SMALL, linear_skip=False), classifier_training=FAST)
    history = train_model("transformer", data, deep_only, device="cpu", progress=False)
    assert history["history"]["train_loss"][-1] < 0.5 * history["history"]["train_loss"][0]


def test_transformer_beats_all_inactive_on_coverage(models: Path) -> None:
    ours = {r["threshold_kind"]: r for r in accuracy_rows(_meta(models / "transformer"))}
    naive = {r["threshold_kind"]: r for r in accuracy_rows(_meta(models / "all_inactive"))}
    assert ours["0.5"]["coverage"] > naive["0.5"]["coverage"] + 0.2
    # at its coverage threshold it covers the target and still removes rows; the
    # constant predictor can only cover by keeping every row
    assert ours["coverage"]["reduction"] > 0.1
    assert naive["coverage"]["reduction"] == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_deployed_outputs_equal_pytorch(models: Path, data: TrainingData, backend: str) -> None:
    theta = data.dataset.theta[data.split.test]
    classifier, _ = load_torch_model(models / "transformer")
    warm, _ = load_torch_model(models / "warmstart")
    scalers = np.load(models / "warmstart" / "scalers.npz")
    x = torch.as_tensor(data.theta_scaler.transform(theta), dtype=torch.float32)
    with torch.no_grad():
        p_torch = torch.sigmoid(classifier(x)).numpy()
        z_torch = warm(x).numpy() * scalers["z_scale"] + scalers["z_mean"]
    predictor = load_predictor(models, "double_integrator", backend=backend)
    assert isinstance(predictor, TransformerPredictor) and predictor.has_warm_start
    assert predictor.backend == backend
    p_batch, z_batch = predictor.predict_batch(theta)
    assert np.max(np.abs(p_batch - p_torch)) < 1e-5
    assert np.max(np.abs(z_batch - z_torch) / np.maximum(np.abs(z_torch), 1.0)) < 1e-5
    for i in range(5):
        p, z = predictor.predict(theta[i])
        np.testing.assert_allclose(p, p_batch[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(z, z_batch[i], rtol=0, atol=1e-12)
    # in float64 the fused forward is the model up to rounding
    x64 = torch.as_tensor(data.theta_scaler.transform(theta))
    with torch.no_grad():
        p64 = torch.sigmoid(classifier.double()(x64)).numpy()
    assert np.max(np.abs(p_batch - p64)) < 1e-6


def test_checkpoint_round_trip(models: Path, data: TrainingData) -> None:
    model, meta = load_torch_model(models / "transformer", "double_integrator")
    state = torch.load(models / "transformer" / "weights.pt", weights_only=True)
    for name, value in model.state_dict().items():
        assert torch.equal(value, state[name]), name
    assert meta["dataset_fingerprint"] == data.dataset.fingerprint
    assert meta["robot"] == "double_integrator"
    assert 0.0 <= meta["threshold"] <= 1.0
    predictor = load_predictor(models / "transformer", warm_start=False)
    assert not predictor.has_warm_start and predictor.threshold == meta["threshold"]
    mask, start = predictor.predict_active(data.dataset.theta[0])
    assert mask.dtype == bool and mask.shape == (data.spec.n_rows,) and start is None
    baseline = load_predictor(models / "svm")
    p, _ = baseline.predict(data.dataset.theta[0])
    assert p.shape == (data.spec.n_rows,) and np.all((p >= 0) & (p <= 1))


def test_training_is_deterministic(data: TrainingData, config: ModelsConfig) -> None:
    short = ModelsConfig(classifier=SMALL_C, classifier_training=TrainConfig(epochs=3, patience=3))
    runs = [
        train_model("transformer", data, short, seed=s, device="cpu", progress=False)
        for s in (5, 5, 6)
    ]
    assert runs[0]["history"] == runs[1]["history"]
    assert runs[0]["metrics"] == runs[1]["metrics"]
    assert runs[0]["history"]["train_loss"] != runs[2]["history"]["train_loss"]


def test_epoch_selection_by_exact_accuracy(data: TrainingData) -> None:
    training = TrainConfig(epochs=4, patience=4, selection="exact")
    meta = train_model(
        "transformer",
        data,
        ModelsConfig(classifier=SMALL_C, classifier_training=training),
        device="cpu",
        progress=False,
    )
    exact, best = meta["history"]["validation_exact"], meta["history"]["best_epoch"]
    assert len(exact) == 4 and all(0.0 <= e <= 1.0 for e in exact)
    if best >= 0:
        assert exact[best] == max(exact)
    with pytest.raises(ConfigError, match="classifier only"):
        bad = ModelsConfig(warm_start=SMALL, warm_start_training=training)
        train_model("warmstart", data, bad, device="cpu", progress=False)


@pytest.mark.parametrize("model", ["transformer", "svm", "all_inactive"])
def test_bad_theta_is_rejected(models: Path, model: str) -> None:
    predictor = load_predictor(models / model)
    d = predictor.n_params
    for bad, message in (
        (np.zeros(d + 1), "shape"),
        (np.zeros((2, 2, d)), "shape"),
        (np.full(d, np.nan), "NaN"),
        (np.r_[np.zeros(d - 1), np.inf], "infinite"),
    ):
        with pytest.raises(InvalidParameterError, match=message):
            predictor.predict(bad)
        with pytest.raises(InvalidParameterError):
            predictor.predict_batch(np.atleast_2d(bad) if bad.ndim < 3 else bad)
    with pytest.raises(InvalidParameterError, match=r"predict_batch|one θ"):
        predictor.predict(np.zeros((2, d)))
    with pytest.raises(InvalidParameterError, match="not numeric"):
        predictor.predict(["a"] * d)


def test_checkpoint_of_another_robot_is_rejected(models: Path) -> None:
    with pytest.raises(CheckpointError, match="robot 'double_integrator', not 'atlas'"):
        load_predictor(models, "atlas")


@pytest.mark.parametrize("file", ["deployed.npz", "model.json", "weights.pt"])
def test_corrupt_checkpoint_is_rejected(models: Path, tmp_path: Path, file: str) -> None:
    import shutil

    copy = tmp_path / "transformer"
    shutil.copytree(models / "transformer", copy)
    raw = bytearray((copy / file).read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (copy / file).write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_predictor(copy)
    with pytest.raises(CheckpointError, match="corrupt"):
        load_torch_model(copy)


def test_missing_model_folder(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError, match="not a model folder"):
        load_predictor(tmp_path)


def test_unknown_model_and_backend(data: TrainingData, models: Path) -> None:
    with pytest.raises(ConfigError, match="unknown model"):
        train_model("xgboost", data)
    with pytest.raises(ConfigError, match="unknown backend"):
        load_predictor(models, backend="fortran")
