"""Training of Π^c (``"transformer"``) and Π^w (``"warmstart"``) on a :class:`TrainingData`.

Π^c learns the active mask (loss of ``classifier_training``); Π^w learns z*
standardised per entry on the training split (MSE). Both start from
``torch.manual_seed(seed)``. Their reported metrics are computed with the
deployed float64 forward (:class:`tmpc.learn.export.NumpyForward`), i.e.
for the model the pipeline runs, not only for its PyTorch original.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tmpc.config import to_dict
from tmpc.learn.checkpoint import save_arrays
from tmpc.learn.export import NumpyForward, export_weights
from tmpc.learn.features import Standardizer, standardized_map, unconstrained_maps
from tmpc.learn.metrics import warm_start_metrics

if TYPE_CHECKING:
    from tmpc.learn.training.settings import ModelsConfig
    from tmpc.learn.training.training_data import TrainingData

__all__ = ["train_transformer"]


def train_transformer(
    name: str,
    data: TrainingData,
    config: ModelsConfig,
    seed: int,
    folder: Path | None,
    device: str,
    progress: bool,
) -> tuple[dict[str, Any], list[str]]:
    """Train Π^c or Π^w; returns ``(model.json content, files written)``."""
    from tmpc.learn.training.fitting import fit

    classifier = name == "transformer"
    arch = config.classifier if classifier else config.warm_start
    training = config.classifier_training if classifier else config.warm_start_training
    split = data.split
    start = time.perf_counter()
    model, loss, targets, output_scaler = _build(data, arch, training, classifier, seed)
    result = fit(
        model,
        loss,
        (data.x("train"), targets[split.train]),
        (data.x("validation"), targets[split.validation]),
        training,
        seed,
        device,
        progress,
        label=f"{data.spec.robot} {name}",
        classification=classifier,
    )
    seconds = time.perf_counter() - start
    weights = export_weights(model, data.spec, data.theta_scaler, output_scaler)
    meta: dict[str, Any] = {
        "kind": name,
        "model_config": to_dict(arch),
        "train_config": to_dict(training),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "training_seconds": seconds,
        "device": result.device,
        "history": {
            "train_loss": result.train_loss,
            "validation_loss": result.validation_loss,
            "validation_exact": result.validation_exact,
            "best_epoch": result.best_epoch,
        },
        **_evaluate(data, NumpyForward(weights), classifier, config.target_coverage),
    }
    files = [] if folder is None else _save(folder, model, weights, data, output_scaler)
    return meta, files


def _build(
    data: TrainingData, arch: Any, training: Any, classifier: bool, seed: int
) -> tuple[Any, Any, np.ndarray, Standardizer | None]:
    """``(model, loss, targets for every instance, z scaler)``, the linear skip pre-fitted."""
    import torch

    from tmpc.learn.training.fitting import make_loss, prefit_linear
    from tmpc.learn.transformer import TokenTransformer

    ds, split = data.dataset, data.split
    output_scaler = None if classifier else Standardizer.fit(ds.z[split.train])
    if output_scaler is None:
        targets = ds.active.astype(np.float64)
        loss = make_loss(training.loss, training.positive_weight)
    else:
        targets = output_scaler.transform(ds.z)
        loss = make_loss("regression")
    skip = None
    if arch.unconstrained_skip:
        z_map, slack_map = unconstrained_maps(data.qp)
        raw = slack_map if classifier else z_map
        skip = standardized_map(raw, data.theta_scaler, ds.theta[split.train])
    torch.manual_seed(seed)
    n_outputs = data.spec.n_rows if classifier else data.spec.n_decision
    model = TokenTransformer(data.spec, arch, n_outputs, skip)
    if arch.linear_skip:
        prefit_linear(
            model.linear,
            data.x("train"),
            targets[split.train],
            classifier,
            training.prefit_iterations,
            training.prefit_l2,
        )
    return model, loss, targets, output_scaler


def _evaluate(
    data: TrainingData, forward: NumpyForward, classifier: bool, target_coverage: float
) -> dict[str, Any]:
    """Validation and test metrics of the deployed forward (and Π^c's threshold)."""
    from tmpc.learn.training.training_data import classifier_metrics

    ds = data.dataset
    index = {part: getattr(data.split, part) for part in ("validation", "test")}
    outputs = {part: forward(ds.theta[rows]) for part, rows in index.items()}
    if classifier:
        tau, metrics = classifier_metrics(data, outputs, target_coverage)
        return {"threshold": tau, "target_coverage": target_coverage, "metrics": metrics}
    return {
        "metrics": {
            part: warm_start_metrics(
                outputs[part], ds.z[rows], data.qp.G, data.qp.linear_terms(ds.theta[rows])[1]
            )
            for part, rows in index.items()
        }
    }


def _save(
    folder: Path,
    model: Any,
    weights: dict[str, np.ndarray],
    data: TrainingData,
    output_scaler: Standardizer | None,
) -> list[str]:
    """Write the PyTorch weights, the deployed arrays and the scalers; their names."""
    import torch

    torch.save(model.state_dict(), folder / "weights.pt")
    save_arrays(folder / "deployed.npz", dict(weights))
    scalers = data.theta_scaler.to_arrays("theta")
    if output_scaler is not None:
        scalers.update(output_scaler.to_arrays("z"))
    save_arrays(folder / "scalers.npz", dict(scalers))
    return ["weights.pt", "deployed.npz", "scalers.npz"]
