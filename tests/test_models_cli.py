"""``tmpc train`` and ``tmpc bench inference`` end to end on a tiny Upkie dataset."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from tmpc.cli.main import main
from tmpc.cli.train import load_config
from tmpc.errors import ConfigError
from tmpc.learn.deploy import load_pipeline_parts

pytest.importorskip("torch")

TINY = """
classifier: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
warm_start: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
classifier_training: {batch_size: 64}
"""


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    from tmpc.datasets.generate import generate
    from tmpc.datasets.spec import GenerationConfig

    root = tmp_path_factory.mktemp("cli")
    config = GenerationConfig(n=200, chunk_size=100, fallback_solvers=())
    generate("upkie", root / "data" / "upkie", config, quiet=True)
    (root / "tiny.yaml").write_text(TINY)
    return root


def _train(root: Path, *extra: str) -> int:
    return main(
        [
            "train", "--robot", "upkie", "--data", str(root / "data" / "upkie"),
            "--out", str(root / "models" / "upkie"), "--results", str(root / "results"),
            "--config", str(root / "tiny.yaml"), "--epochs", "2", "--device", "cpu",
            "--quiet", *extra,
        ]
    )  # fmt: skip


def test_train_writes_checkpoints_and_accuracy_table(workspace: Path) -> None:
    assert _train(workspace, "--model", "transformer,warmstart,all_inactive") == 0
    for name in ("transformer", "warmstart", "all_inactive"):
        assert (workspace / "models" / "upkie" / name / "model.json").exists()
        assert (workspace / "models" / "upkie" / name / "run.json").exists()
    with (workspace / "results" / "accuracy.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    keys = {(r["robot"], r["model"], r["threshold_kind"]) for r in rows}
    models, kinds = ("transformer", "all_inactive"), ("0.5", "coverage")
    assert keys == {("upkie", m, k) for m in models for k in kinds}
    for row in rows:
        assert 0.0 <= float(row["coverage"]) <= 1.0 and 0.0 <= float(row["reduction"]) <= 1.0
    robot, predictor = load_pipeline_parts(workspace / "models" / "upkie", "upkie")
    assert robot.name == "upkie" and predictor.has_warm_start
    p, z = predictor.predict(robot.sample(1, seed=3)[0])
    assert p.shape == (robot.qp.m,) and z is not None and z.shape == (robot.qp.n,)


def test_bench_inference_writes_its_table(workspace: Path) -> None:
    if not (workspace / "models" / "upkie" / "transformer").exists():
        assert _train(workspace, "--model", "transformer,warmstart,all_inactive") == 0
    out = workspace / "bench"
    status = main(
        [
            "bench", "inference", "--robots", "upkie", "--models", str(workspace / "models"),
            "--data", str(workspace / "data"), "--out", str(out), "--calls", "30",
            "--warmup", "5", "--repeats", "2", "--batch", "8", "--quiet",
        ]
    )  # fmt: skip
    assert status == 0
    with (out / "inference.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    models = {r["model"] for r in rows}
    assert {"transformer", "transformer[classifier]", "warmstart", "all_inactive"} <= models
    assert all(np.isfinite(float(r["batch1_median_us"])) for r in rows)
    assert (out / "inference.run.json").exists()


def test_train_reuses_up_to_date_models_and_retrains_corrupt_or_changed_ones(
    workspace: Path, capsys
) -> None:
    folder = workspace / "resume" / "upkie"
    args = ("--model", "lr,all_inactive")

    def train(*extra: str) -> str:
        status = main(
            [
                "train", "--robot", "upkie", "--data", str(workspace / "data" / "upkie"),
                "--out", str(folder), "--results", str(workspace / "resume_results"),
                "--quiet", *args, *extra,
            ]
        )  # fmt: skip
        assert status == 0
        return capsys.readouterr().out

    assert "reused" not in train()
    first = (folder / "lr" / "model.json").read_text()
    reused = train()
    assert reused.count("reused") == 2
    assert (folder / "lr" / "model.json").read_text() == first
    (folder / "lr" / "estimator.pkl").write_bytes(b"truncated")
    assert train().count("reused") == 1  # the corrupt lr folder is trained again
    assert train("--seed", "1").count("reused") == 0  # another seed: another model
    assert train("--retrain").count("reused") == 0


def test_changed_tokens_retrain_the_transformers_only(workspace: Path) -> None:
    import json

    from tmpc.cli.train import up_to_date

    assert _train(workspace, "--model", "transformer,lr") == 0
    models = workspace / "models" / "upkie"
    config = load_config(workspace / "tiny.yaml", 2, "upkie")
    meta = json.loads((models / "lr" / "model.json").read_text())
    spec, fingerprint = meta["spec"], meta["dataset_fingerprint"]
    one_token = {**spec, "tokens": [["theta", list(range(spec["n_params"]))]]}
    for name in ("transformer", "lr"):
        assert up_to_date(models / name, name, fingerprint, config, 0, spec) is not None
    assert (
        up_to_date(models / "transformer", "transformer", fingerprint, config, 0, one_token) is None
    )
    assert up_to_date(models / "lr", "lr", fingerprint, config, 0, one_token) is not None
    other_rows = {**spec, "row_side": [0] * len(spec["row_side"])}
    assert up_to_date(models / "lr", "lr", fingerprint, config, 0, other_rows) is None


def test_train_rejects_a_dataset_of_another_robot(workspace: Path, capsys) -> None:
    status = main(
        ["train", "--robot", "atlas", "--data", str(workspace / "data" / "upkie"),
         "--out", str(workspace / "x"), "--model", "all_inactive", "--quiet"]
    )  # fmt: skip
    assert status == 2
    assert "not 'atlas'" in capsys.readouterr().err


def test_config_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("classifier: {d_model: 10, n_heads: 3}\n")
    with pytest.raises(ConfigError, match="multiple"):
        load_config(bad)
    bad.write_text("classifer: {}\n")
    with pytest.raises(ConfigError, match="unknown field"):
        load_config(bad)
    with pytest.raises(ConfigError, match="positive"):
        load_config(None, epochs=0)
