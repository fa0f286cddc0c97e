"""Training of Π^c (``"transformer"``) and Π^w (``"warmstart"``) on a :class:`TrainingData`.

Π^c learns the active mask (loss of ``classifier_training``); Π^w learns z*
standardised per entry on the training split (MSE). Both start from
``torch.manual_seed(seed)``. Their reported metrics are computed with the
deployed float64 forward (:class:`tmpc.models.export.NumpyForward`), i.e.
for the model the pipeline runs, not only for its PyTorch original.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tmpc.config import to_dict
from tmpc.models.checkpoint import save_arrays
from tmpc.models.export import NumpyForward, export_weights
from tmpc.models.features import Standardizer, standardized_map, unconstrained_maps
from tmpc.models.metrics import warm_start_metrics

if TYPE_CHECKING:
    from tmpc.models.trainers import ModelsConfig, TrainingData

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
    import torch

    from tmpc.models.fit import fit, make_loss, prefit_linear
    from tmpc.models.trainers import classifier_metrics
    from tmpc.models.transformer import TokenTransformer

    classifier = name == "transformer"
    arch = config.classifier if classifier else config.warm_start
    training = config.classifier_training if classifier else config.warm_start_training
    ds, split = data.dataset, data.split
    z_map, slack_map = unconstrained_maps(data.qp)
    output_scaler = None if classifier else Standardizer.fit(ds.z[split.train])
    if classifier:
        targets = ds.active.astype(np.float64)
        loss = make_loss(training.loss, training.positive_weight)
    else:
        assert output_scaler is not None
        targets = output_scaler.transform(ds.z)
        loss = make_loss("regression")
    skip = None
    if arch.unconstrained_skip:
        skip = standardized_map(
            slack_map if classifier else z_map, data.theta_scaler, ds.theta[split.train]
        )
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
    weights = export_weights(model, data.spec, data.theta_scaler, output_scaler)
    forward = NumpyForward(weights)
    outputs = {part: forward(ds.theta[getattr(split, part)]) for part in ("validation", "test")}
    meta: dict[str, Any] = {
        "kind": name,
        "model_config": to_dict(arch),
        "train_config": to_dict(training),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "training_seconds": result.seconds,
        "device": result.device,
        "history": {
            "train_loss": result.train_loss,
            "validation_loss": result.validation_loss,
            "validation_exact": result.validation_exact,
            "best_epoch": result.best_epoch,
        },
    }
    if classifier:
        tau, metrics = classifier_metrics(data, outputs, config.target_coverage)
        meta.update(threshold=tau, target_coverage=config.target_coverage, metrics=metrics)
    else:
        meta["metrics"] = {
            part: warm_start_metrics(
                outputs[part],
                ds.z[getattr(split, part)],
                data.qp.G,
                data.qp.linear_terms(ds.theta[getattr(split, part)])[1],
            )
            for part in ("validation", "test")
        }
    files: list[str] = []
    if folder is not None:
        torch.save(model.state_dict(), folder / "weights.pt")
        save_arrays(folder / "deployed.npz", dict(weights))
        scalers = data.theta_scaler.to_arrays("theta")
        if output_scaler is not None:
            scalers.update(output_scaler.to_arrays("z"))
        save_arrays(folder / "scalers.npz", dict(scalers))
        files = ["weights.pt", "deployed.npz", "scalers.npz"]
    return meta, files
