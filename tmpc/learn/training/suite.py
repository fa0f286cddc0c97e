"""Train, evaluate and save every model of one robot's dataset.

:class:`TrainingData` is a dataset with what the models need around it: the
robot's :class:`ProblemSpec` and parametric QP, the paper's 80/20 split (with
its validation part) and the θ standardisation fitted on the training split.
:func:`train_model` trains one model by name (:data:`MODELS`), evaluates it on
the validation and test splits and, given a folder, saves it there
(:mod:`tmpc.learn.checkpoint`). The returned ``model.json`` content feeds
:func:`accuracy_rows` (``results/accuracy.csv``).

Thresholds: every active-set model is evaluated at the fixed threshold 0.5
(``threshold_kind = "0.5"``, the paper's setting) and at the largest threshold
that covers ``target_coverage`` of the *validation* instances
(``"coverage"``, what the pipeline uses); both are reported on the test split.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from tmpc.config import to_dict
from tmpc.errors import ConfigError
from tmpc.learn.baselines import fit_baseline
from tmpc.learn.checkpoint import save_arrays, write_model_json
from tmpc.learn.training.settings import MODELS, ModelsConfig
from tmpc.learn.training.training_data import (
    PARTS,
    THRESHOLD_KINDS,
    TrainingData,
    classifier_metrics,
)

__all__ = ["accuracy_rows", "train_model"]


def _base_meta(data: TrainingData, name: str, kind: str, seed: int, split_seed: int) -> dict:
    ds = data.dataset
    return {
        "name": name,
        "kind": kind,
        "robot": data.spec.robot,
        "robot_config": ds.robot_config,
        "robot_spec": ds.meta.get("robot_spec", ds.robot),
        "robot_overrides": ds.meta.get("robot_overrides", {}),
        "spec": data.spec.to_dict(),
        "dataset_fingerprint": ds.fingerprint,
        "dataset_path": str(ds.path) if ds.path is not None else None,
        "dataset_instances": len(ds),
        "split_seed": split_seed,
        "split_sizes": {k: int(getattr(data.split, k).size) for k in PARTS},
        "seed": seed,
    }


def train_model(
    name: str,
    data: TrainingData,
    config: ModelsConfig | None = None,
    *,
    seed: int = 0,
    out: Path | str | None = None,
    device: str = "auto",
    progress: bool = True,
) -> dict[str, Any]:
    """Train model ``name`` (one of :data:`MODELS`); returns (and saves) its ``model.json``."""
    config = config or ModelsConfig()
    if name not in MODELS:
        raise ConfigError(f"unknown model {name!r}; choose one of {', '.join(MODELS)} or all")
    folder = Path(out) if out is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    if name in ("transformer", "warmstart"):
        from tmpc.learn.training.neural import train_transformer

        meta, files = train_transformer(name, data, config, seed, folder, device, progress)
    else:
        meta, files = _train_baseline(name, data, config, seed, folder)
    meta = {**_base_meta(data, name, meta.pop("kind"), seed, config.split_seed), **meta}
    if folder is not None:
        from tmpc.provenance import write_run_info

        write_model_json(folder, meta, files)
        write_run_info(folder, config, model=name, robot=data.spec.robot)
    return meta


def _train_baseline(
    name: str, data: TrainingData, config: ModelsConfig, seed: int, folder: Path | None
) -> tuple[dict[str, Any], list[str]]:
    fitted = fit_baseline(
        name,
        (data.x("train"), data.active("train")),
        (data.x("validation"), data.active("validation")),
        seed,
        config.baselines,
    )
    scores = {part: fitted.scores(data.x(part)) for part in ("validation", "test")}
    tau, metrics = classifier_metrics(data, scores, config.target_coverage)
    files: list[str] = []
    if folder is not None:
        save_arrays(folder / "scalers.npz", dict(data.theta_scaler.to_arrays("theta")))
        files.append("scalers.npz")
        if fitted.estimator is None:
            save_arrays(folder / "naive.npz", {"constant": fitted.constant})
            files.append("naive.npz")
        else:
            with (folder / "estimator.pkl").open("wb") as handle:
                pickle.dump(fitted, handle, protocol=pickle.HIGHEST_PROTOCOL)
            files.append("estimator.pkl")
    meta = {
        "kind": "naive" if fitted.estimator is None else "baseline",
        "threshold": tau,
        "target_coverage": config.target_coverage,
        "model_config": {"params": fitted.params, **to_dict(config.baselines)},
        "search": fitted.search,
        "training_seconds": float(sum(s["fit_seconds"] for s in fitted.search)),
        "metrics": metrics,
    }
    return meta, files


def accuracy_rows(meta: dict[str, Any], split: str = "test") -> list[dict[str, Any]]:
    """Rows of ``results/accuracy.csv`` for one trained active-set model."""
    rows = []
    for kind, values in meta["metrics"].get(split, {}).items():
        if kind not in THRESHOLD_KINDS:
            continue
        rows.append(
            {
                "robot": meta["robot"],
                "model": meta["name"],
                "threshold_kind": kind,
                "split": split,
                "instances": meta["split_sizes"][split],
                "rows": len(meta["spec"]["row_quantity"]),
                "dataset_fingerprint": meta["dataset_fingerprint"],
                **values,
            }
        )
    return rows
