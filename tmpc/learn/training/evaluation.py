r"""The rows of ``results/accuracy.csv``: every active-set model scored on the test split.

Each model is scored with its deployed predictor (the one the controller runs)
at both threshold kinds (``"0.5"``, the paper's; ``"coverage"``, the
validation-chosen threshold the pipeline uses) with
:func:`tmpc.learn.metrics.active_set_metrics`, plus what tells what an exact
accuracy means on a protocol:

* ``exact_accuracy_nonempty`` — on the test instances with at least one active
  row (closed-loop data are mostly empty sets, which an always-empty
  predictor gets right);
* ``exact_accuracy_unseen`` — on the test instances whose true active set never
  occurs in the training split (no memorising predictor can get them);
* ``share_nonempty``, ``share_unseen`` — the fractions of the test split these
  subsets are (NaN accuracy when a subset is empty).

:func:`previous_shifted_rows` adds the closed-loop naive baseline
``previous_shifted``: at step ``t`` of an episode it predicts the true active
set of step ``t − 1`` shifted by one MPC stage (row ``(k + 1, q)`` becomes row
``(k, q)``; the last stage keeps its own rows; rows of no stage keep their
value), the warm start every practitioner uses; at an episode's first step it
predicts the empty set. It is a binary predictor: both threshold kinds carry
the same mask.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.learn.features import ProblemSpec
from tmpc.learn.metrics import active_set_metrics
from tmpc.learn.training.training_data import THRESHOLD_KINDS, TrainingData
from tmpc.qp.range_space_data import stage_shift

__all__ = [
    "PREVIOUS_SHIFTED",
    "model_rows",
    "previous_shifted_rows",
    "protocol_metrics",
    "shift_map",
    "shifted",
]

#: Name of the closed-loop naive baseline (rows of ``accuracy.csv``).
PREVIOUS_SHIFTED = "previous_shifted"

BoolArray = NDArray[np.bool_]


def shift_map(spec: ProblemSpec) -> NDArray[np.int64]:
    """``(m,)`` row whose previous value each row takes in :func:`shifted`: the
    :func:`tmpc.qp.range_space_data.shift_map` of the spec's rows (row ``(k + 1, q, s)``
    becomes ``(k, q, s)``; the last stage and rows of no stage keep their own value)."""
    return stage_shift(spec.row_stage, spec.row_quantity, spec.row_side)


def shifted(previous: BoolArray, source: NDArray[np.int64]) -> BoolArray:
    """The previous step's active masks ``(N, m)`` shifted by one stage (:func:`shift_map`)."""
    return np.asarray(previous, dtype=bool)[..., source]


def protocol_metrics(true: BoolArray, predicted: BoolArray, train_sets: set[bytes]) -> dict:
    """The metrics of :func:`active_set_metrics` and the subset accuracies (module docstring)."""
    metrics: dict[str, float] = active_set_metrics(true, predicted)
    exact = np.all(true == predicted, axis=1)
    nonempty = true.any(axis=1)
    unseen = np.array([row.tobytes() not in train_sets for row in np.packbits(true, axis=1)])
    for name, subset in (("nonempty", nonempty), ("unseen", unseen)):
        metrics[f"exact_accuracy_{name}"] = float(exact[subset].mean()) if subset.any() else np.nan
        metrics[f"share_{name}"] = float(subset.mean()) if subset.size else np.nan
    return metrics


def _train_sets(data: TrainingData) -> set[bytes]:
    return {row.tobytes() for row in np.packbits(data.active("train"), axis=1)}


def _row(meta: Mapping[str, Any], data: TrainingData, kind: str, threshold: float) -> dict:
    return {
        "protocol": data.dataset.protocol,
        "robot": data.spec.robot,
        "model": meta["name"],
        "threshold_kind": kind,
        "threshold": threshold,
        "split": "test",
        "instances": int(data.split.test.size),
        "rows": data.spec.n_rows,
        "dataset_fingerprint": data.dataset.fingerprint,
    }


def model_rows(meta: Mapping[str, Any], data: TrainingData, folder: Path) -> list[dict[str, Any]]:
    """The accuracy rows of the active-set model saved in ``folder`` (both threshold kinds)."""
    from tmpc.learn.deploy import load_predictor

    predictor = load_predictor(folder, data.spec.robot, warm_start=False)
    scores, _ = predictor.predict_batch(data.dataset.theta[data.split.test])
    true, train_sets = data.active("test"), _train_sets(data)
    thresholds = dict(zip(THRESHOLD_KINDS, (0.5, float(meta["threshold"])), strict=True))
    return [
        {**_row(meta, data, kind, t), **protocol_metrics(true, scores >= t, train_sets)}
        for kind, t in thresholds.items()
    ]


def previous_shifted_rows(data: TrainingData) -> list[dict[str, Any]]:
    """The ``previous_shifted`` rows (closed-loop data only; ``[]`` for i.i.d. data)."""
    dataset = data.dataset
    if dataset.protocol != "closed_loop":
        return []
    test = data.split.test
    position = {int(i): p for p, i in enumerate(dataset.index)}
    predicted = np.zeros((test.size, data.spec.n_rows), dtype=bool)
    source = shift_map(data.spec)
    for j, row in enumerate(test):
        previous = position.get(int(dataset.index[row]) - 1)
        if dataset.steps[row] > 0 and previous is not None:
            predicted[j] = shifted(dataset.active[previous], source)
    metrics = protocol_metrics(data.active("test"), predicted, _train_sets(data))
    meta = {"name": PREVIOUS_SHIFTED}
    return [{**_row(meta, data, kind, 0.5), **metrics} for kind in THRESHOLD_KINDS]
