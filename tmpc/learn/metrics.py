r"""How good a predicted active set is, and the coverage-targeted threshold.

For instances ``j`` with true active set ``A_j`` and predicted set
``Â_j = {i : p_{ij} >= τ}`` over ``m`` rows:

* **exact accuracy** — fraction of instances with ``Â_j = A_j`` (the paper's
  Fig. 6 metric);
* **row accuracy** — fraction of (instance, row) labels right;
* **precision, recall, F1** — micro-averaged over all (instance, row) labels
  (precision is 0 when nothing is predicted active, as scikit-learn's
  ``zero_division=0``);
* **coverage** — fraction of instances with ``Â_j ⊇ A_j``: then the reduced QP
  that keeps only ``Â_j`` has the same optimum as the full QP (the paper's
  Lemma 1), so the pipeline needs no fallback;
* **reduction** — ``1 - |Â_j| / m``, averaged over instances: the fraction of
  rows the reduced QP drops (the paper's Fig. 4).

:func:`coverage_threshold` picks the largest τ at which a target fraction of
(validation) instances is covered: instance ``j`` is covered iff
``τ <= s_j = \min_{i ∈ A_j} p_{ij}``.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tmpc.errors import ConfigError

__all__ = [
    "ACCURACY_COLUMNS",
    "active_set_metrics",
    "coverage_threshold",
    "warm_start_metrics",
    "write_accuracy_csv",
]

#: Columns of ``results/accuracy.csv`` (one row per robot, model, threshold kind).
ACCURACY_COLUMNS = (
    "protocol",
    "robot",
    "model",
    "threshold_kind",
    "threshold",
    "split",
    "instances",
    "rows",
    "exact_accuracy",
    "row_accuracy",
    "precision",
    "recall",
    "f1",
    "coverage",
    "reduction",
    "mean_predicted_active",
    "mean_true_active",
    "exact_accuracy_nonempty",
    "exact_accuracy_unseen",
    "share_nonempty",
    "share_unseen",
    "dataset_fingerprint",
)


def active_set_metrics(true: ArrayLike, predicted: ArrayLike) -> dict[str, float]:
    """The metrics of the module docstring for boolean ``(N, m)`` masks."""
    true = np.asarray(true, dtype=bool)
    predicted = np.asarray(predicted, dtype=bool)
    if true.shape != predicted.shape or true.ndim != 2:
        raise ConfigError(
            f"active_set_metrics: masks of shapes {true.shape} and {predicted.shape}; "
            "both must be (instances, rows)"
        )
    tp = float(np.sum(true & predicted))
    fp = float(np.sum(~true & predicted))
    fn = float(np.sum(true & ~predicted))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    m = max(true.shape[1], 1)
    return {
        "exact_accuracy": float(np.mean(np.all(true == predicted, axis=1))),
        "row_accuracy": float(np.mean(true == predicted)),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "coverage": float(np.mean(~np.any(true & ~predicted, axis=1))),
        "reduction": float(np.mean(1.0 - predicted.sum(axis=1) / m)),
        "mean_predicted_active": float(np.mean(predicted.sum(axis=1))),
        "mean_true_active": float(np.mean(true.sum(axis=1))),
    }


def coverage_threshold(probabilities: ArrayLike, active: ArrayLike, target: float) -> float:
    """Largest τ at which at least ``target`` of the instances are covered.

    Parameters
    ----------
    probabilities:
        ``(N, m)`` predicted scores in ``[0, 1]``.
    active:
        ``(N, m)`` true active masks.
    target:
        Fraction of instances to cover, in ``(0, 1]``.

    Returns
    -------
    τ in ``[0, 1]``; rows with ``p >= τ`` are predicted active. Instances
    without active rows are always covered.
    """
    if not 0.0 < target <= 1.0:
        raise ConfigError(f"target coverage must be in (0, 1], got {target}")
    p = np.asarray(probabilities, dtype=float)
    active = np.asarray(active, dtype=bool)
    weakest = np.where(active, p, np.inf).min(axis=1, initial=np.inf)  # s_j
    order = np.sort(weakest)
    allowed_misses = int(np.floor((1.0 - target) * order.size + 1e-9))
    tau = order[min(allowed_misses, order.size - 1)] if order.size else 1.0
    return float(min(tau, 1.0))


def warm_start_metrics(
    predicted: ArrayLike, optimal: ArrayLike, G: ArrayLike, h: ArrayLike
) -> dict[str, float]:
    r"""Quality of predicted decision vectors ``ẑ`` against ``z*``.

    ``relative_error`` is ``‖ẑ - z*‖₂ / max(‖z*‖₂, 1e-12)`` per instance;
    ``violation`` is ``max_i (G ẑ - h(θ))_i^+`` per instance (``h`` given per
    instance, ``(N, m)``), in the units of the constraints. Means, medians and
    90th percentiles are reported.
    """
    z_hat = np.asarray(predicted, dtype=float)
    z = np.asarray(optimal, dtype=float)
    relative = np.linalg.norm(z_hat - z, axis=1) / np.maximum(np.linalg.norm(z, axis=1), 1e-12)
    G = np.asarray(G, dtype=float)
    violation = np.maximum(z_hat @ G.T - np.asarray(h, dtype=float), 0.0).max(axis=1, initial=0)
    return {
        "relative_error_mean": float(relative.mean()),
        "relative_error_median": float(np.median(relative)),
        "relative_error_p90": float(np.quantile(relative, 0.9)),
        "max_violation_mean": float(violation.mean()),
        "max_violation_median": float(np.median(violation)),
        "max_violation_p90": float(np.quantile(violation, 0.9)),
        "feasible_fraction_1e-6": float(np.mean(violation <= 1e-6)),
    }


def write_accuracy_csv(rows: Iterable[Mapping[str, Any]], path: Path | str) -> Path:
    """Merge ``rows`` into the tidy CSV at ``path`` (same protocol/robot/model/kind: replaced).

    Rows without a ``protocol`` (and those of a CSV written before the column)
    count as ``iid``.
    """
    path = Path(path)
    key = ("protocol", "robot", "model", "threshold_kind")
    merged: dict[tuple[str, ...], dict[str, Any]] = {}
    if path.exists():
        with path.open(newline="") as handle:
            for old in csv.DictReader(handle):
                old.setdefault("protocol", "iid")
                merged[tuple(old[k] for k in key)] = dict(old)
    for new in rows:
        new = {"protocol": "iid", **new}
        merged[tuple(str(new[k]) for k in key)] = {c: new.get(c, "") for c in ACCURACY_COLUMNS}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=ACCURACY_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for name in sorted(merged):
            writer.writerow(merged[name])
    return path
