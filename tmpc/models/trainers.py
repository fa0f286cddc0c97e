"""Train, evaluate and save every model of one robot's dataset.

:class:`TrainingData` is a dataset with what the models need around it: the
robot's :class:`ProblemSpec` and parametric QP, the paper's 80/20 split (with
its validation part) and the θ standardisation fitted on the training split.
:func:`train_model` trains one model by name (:data:`MODELS`), evaluates it on
the validation and test splits and, given a folder, saves it there
(:mod:`tmpc.models.checkpoint`). The returned ``model.json`` content feeds
:func:`accuracy_rows` (``results/accuracy.csv``).

Thresholds: every active-set model is evaluated at the fixed threshold 0.5
(``threshold_kind = "0.5"``, the paper's setting) and at the largest threshold
that covers ``target_coverage`` of the *validation* instances
(``"coverage"``, what the pipeline uses); both are reported on the test split.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tmpc.config import to_dict
from tmpc.dataset import Dataset, Split
from tmpc.errors import ConfigError
from tmpc.models.baselines import BASELINES, NAIVE, BaselineConfig, fit_baseline
from tmpc.models.checkpoint import save_arrays, write_model_json
from tmpc.models.features import ProblemSpec, Standardizer
from tmpc.models.fit import TrainConfig
from tmpc.models.metrics import active_set_metrics, coverage_threshold
from tmpc.models.transformer import TransformerConfig

__all__ = [
    "MODELS",
    "ROBOT_DEFAULTS",
    "ModelsConfig",
    "TrainingData",
    "accuracy_rows",
    "default_config",
    "merge_fields",
    "train_model",
]

#: Every model ``tmpc train --model`` knows, in report order.
MODELS = ("transformer", "warmstart", *BASELINES, *NAIVE)
THRESHOLD_KINDS = ("0.5", "coverage")
PARTS = ("train", "validation", "test")


def _warm_start() -> TransformerConfig:
    return TransformerConfig(dropout=0.0, linear_skip=True)


@dataclass(frozen=True)
class ModelsConfig:
    """Everything ``tmpc train`` can be configured with (``--config`` YAML).

    Attributes
    ----------
    classifier:
        Architecture of Π^c.
    classifier_training:
        Training of Π^c.
    warm_start:
        Architecture of Π^w.
    warm_start_training:
        Training of Π^w (its ``loss`` and ``positive_weight`` are unused: MSE).
    baselines:
        Budget of the scikit-learn baselines.
    target_coverage:
        Fraction of validation instances the coverage threshold must cover.
    split_seed:
        Seed of the 80/20 split (the same for every model and benchmark).
    """

    classifier: TransformerConfig = field(default_factory=TransformerConfig)
    classifier_training: TrainConfig = field(default_factory=TrainConfig)
    warm_start: TransformerConfig = field(default_factory=_warm_start)
    warm_start_training: TrainConfig = field(default_factory=TrainConfig)
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    target_coverage: float = 0.995
    split_seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.target_coverage <= 1.0:
            raise ConfigError(f"target_coverage must be in (0, 1], got {self.target_coverage}")


_SMALL = {"d_model": 16, "n_heads": 2, "d_feedforward": 32}

#: Per-robot changes to :class:`ModelsConfig`'s defaults (fields as in the YAML file),
#: chosen on the *validation* split of the default datasets (``tmpc data``, 20 000
#: instances, seed 0); test-split exact accuracy at threshold 0.5 quoted for reference:
#:
#: * Crazyflie (m = 320, 5 tokens): the defaults, d = 32 with dropout 0.1 (41.1 %;
#:   without dropout 38.6 %, d = 64 33.8 %, with the linear skip 33.8 %).
#: * Upkie (m = 100, 5 scalar tokens): d = 16 without dropout (90.9 % after 486
#:   epochs; d = 32 89.3 %), 3× cheaper at inference.
#: * Atlas (m = 116, 29 joint tokens): d = 16, linear skip pre-fitted by logistic
#:   regression, coupling layer, learning rate 5e-4 (93.8 %; d = 32 without the
#:   skip 84.4 %, logistic regression alone 92.8 %): most of its active set is
#:   linear in θ, and the bigger encoder over-fits within a few epochs.
ROBOT_DEFAULTS: dict[str, dict[str, Any]] = {
    "upkie": {"classifier": {**_SMALL, "dropout": 0.0}, "warm_start": _SMALL},
    "atlas": {
        "classifier": {**_SMALL, "dropout": 0.0, "linear_skip": True, "coupling": True},
        "classifier_training": {"learning_rate": 5e-4},
        "warm_start": _SMALL,
    },
}


def merge_fields(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``update``, nested mappings merged key by key."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge_fields(merged[key], value)
        else:
            merged[key] = value
    return merged


def default_config(robot: str | None = None) -> ModelsConfig:
    """:class:`ModelsConfig` with the changes of :data:`ROBOT_DEFAULTS` for ``robot``."""
    from tmpc.config import from_dict

    values = merge_fields(to_dict(ModelsConfig()), ROBOT_DEFAULTS.get(robot or "", {}))
    return from_dict(ModelsConfig, values)


@dataclass(frozen=True, eq=False)
class TrainingData:
    """A dataset with its problem, split and θ standardisation.

    Attributes
    ----------
    dataset:
        The instances.
    spec:
        The problem's tokens and rows.
    qp:
        The robot's :class:`~tmpc.qp.ParametricQP` (for the unconstrained maps
        and the feasibility of warm starts).
    split:
        Train / validation / test indices.
    theta_scaler:
        Standardisation of θ fitted on the training split.
    """

    dataset: Dataset
    spec: ProblemSpec
    qp: Any
    split: Split
    theta_scaler: Standardizer

    @classmethod
    def build(
        cls,
        dataset: Dataset,
        robot: Any = None,
        *,
        split_seed: int = 0,
        spec: ProblemSpec | None = None,
        qp: Any = None,
    ) -> TrainingData:
        """From a dataset and its robot (rebuilt from ``dataset.json`` when omitted)."""
        if spec is None or qp is None:
            robot = robot if robot is not None else rebuild_robot(dataset)
            spec, qp = ProblemSpec.from_robot(robot), robot.qp
        shapes = {"theta": spec.n_params, "active": spec.n_rows, "z": spec.n_decision}
        for name, size in shapes.items():
            got = getattr(dataset, name).shape[1]
            if got != size:
                raise ConfigError(
                    f"dataset {dataset.path or dataset.robot}: {name} has {got} columns but the "
                    f"robot {spec.robot} has {size}; regenerate the dataset with `tmpc data` "
                    "for this robot config"
                )
        split = dataset.split(split_seed)
        if min(split.train.size, split.validation.size, split.test.size) == 0:
            raise ConfigError(
                f"dataset of {len(dataset)} instances is too small to split into "
                "train/validation/test; generate more instances"
            )
        return cls(dataset, spec, qp, split, Standardizer.fit(dataset.theta[split.train]))

    def x(self, part: str) -> np.ndarray:
        """Standardised θ of ``part`` (``"train"``, ``"validation"``, ``"test"``)."""
        return self.theta_scaler.transform(self.dataset.theta[getattr(self.split, part)])

    def active(self, part: str) -> np.ndarray:
        """True active masks of ``part``."""
        return self.dataset.active[getattr(self.split, part)]


def rebuild_robot(dataset: Dataset) -> Any:
    """The robot a dataset was generated for, from its ``dataset.json``."""
    from tmpc.datagen import RobotSpec

    name = str(dataset.meta.get("robot_spec", dataset.robot))
    return RobotSpec(name, dict(dataset.meta.get("robot_overrides", {}))).build()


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


def classifier_metrics(
    data: TrainingData, scores: dict[str, np.ndarray], target: float
) -> tuple[float, dict[str, Any]]:
    """``(coverage threshold, metrics per split and threshold kind)`` of validation/test scores."""
    tau = coverage_threshold(scores["validation"], data.active("validation"), target)
    metrics: dict[str, Any] = {}
    for part in ("validation", "test"):
        metrics[part] = {
            kind: {"threshold": t, **active_set_metrics(data.active(part), scores[part] >= t)}
            for kind, t in zip(THRESHOLD_KINDS, (0.5, tau), strict=True)
        }
    return tau, metrics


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
        from tmpc.models.train_transformer import train_transformer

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
