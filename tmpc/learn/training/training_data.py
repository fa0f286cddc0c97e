"""A dataset prepared for training: split, problem structure, θ standardisation.

:class:`TrainingData` is a dataset with what the models need around it: the
robot's :class:`~tmpc.learn.features.ProblemSpec` and parametric QP, the
paper's 80/20 split (with its validation part) and the θ standardisation fitted
on the training split. :func:`classifier_metrics` scores an active-set model's
validation and test predictions at both thresholds:

* ``"0.5"``, the paper's setting;
* ``"coverage"``, the largest threshold that covers ``target_coverage`` of the
  *validation* instances (what the pipeline uses).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tmpc.datasets.store import Dataset, Split
from tmpc.errors import ConfigError
from tmpc.learn.features import ProblemSpec, Standardizer
from tmpc.learn.metrics import active_set_metrics, coverage_threshold

__all__ = ["PARTS", "THRESHOLD_KINDS", "TrainingData", "classifier_metrics", "rebuild_robot"]


THRESHOLD_KINDS = ("0.5", "coverage")


PARTS = ("train", "validation", "test")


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
        The robot's :class:`~tmpc.qp.parametric.ParametricQP` (for the unconstrained maps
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
    from tmpc.datasets.spec import RobotSpec

    name = str(dataset.meta.get("robot_spec", dataset.robot))
    return RobotSpec(name, dict(dataset.meta.get("robot_overrides", {}))).build()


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
