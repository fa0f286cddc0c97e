"""The paper's Fig. 3 (reduction of inactive constraints) and Fig. 6 (accuracy of the models).

Fig. 3, per robot, in % of the QP's rows removed before the reduced solve:
ours as predicted by the transformer at its coverage threshold on the test
split (``accuracy.csv``) and/or as kept in the sweep (``speedups.csv``), the
rows truly inactive at the optimum (the dataset card: the most an exact
prediction can remove), and the paper's value (hatched).

Fig. 6 has two panels, both on the test split:

* **(a) exact active-set accuracy at the threshold 0.5** — the fraction of
  test problems whose predicted active set equals the true one, the paper's
  metric — for the six models (and the naive predictors), with the paper's
  values as red diamonds;
* **(b) coverage at the coverage threshold** — the fraction of test problems
  whose predicted set contains the true active set (then the reduced QP is
  exact, the paper's Lemma 1), with the threshold chosen on the validation
  split; labels: the reduction reached at that threshold.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.outputs.figures.style import COLOURS, PAPER_STYLE, label_bars, pyplot
from tmpc.outputs.schemas import MODELS, NAIVE_MODELS, ROBOT_LABELS, ROBOTS, ordered

__all__ = ["accuracy_figure", "reduction_figure", "reduction_values"]


def reduction_values(
    accuracy: pd.DataFrame | None,
    speedups: pd.DataFrame | None,
    cards: dict[str, dict[str, Any]],
) -> pd.DataFrame:
    """Per robot: the reductions (%) of Fig. 3, one column per source (NaN where absent)."""
    robots = set(cards)
    if accuracy is not None:
        robots |= set(accuracy["robot"].astype(str))
    if speedups is not None and "reduction" in speedups.columns:
        robots |= set(speedups["robot"].astype(str))
    rows = []
    for robot in ordered(robots, ROBOTS):
        row: dict[str, Any] = {"robot": robot, "paper": paper.REDUCTION.get(robot, np.nan)}
        if accuracy is not None:
            pick = accuracy[
                (accuracy["robot"] == robot)
                & (accuracy["model"] == "transformer")
                & (accuracy["threshold_kind"].astype(str) == "coverage")
            ]
            row["predicted"] = 100 * float(pick["reduction"].iloc[0]) if len(pick) else np.nan
        if speedups is not None and "reduction" in speedups.columns:
            values = speedups.loc[speedups["robot"] == robot, "reduction"].dropna()
            row["sweep"] = 100 * float(values.mean()) if len(values) else np.nan
        card = cards.get(robot, {}).get("active_sets", {})
        inactive = card.get("fraction_rows_inactive")
        row["truly_inactive"] = 100 * float(inactive) if inactive is not None else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def reduction_figure(values: pd.DataFrame) -> Any:
    """Fig. 3 from :func:`reduction_values`."""
    plt = pyplot()
    columns = {
        "predicted": ("ours: transformer, coverage threshold (test)", {"color": COLOURS["tmpc"]}),
        "sweep": ("ours: rows removed in the sweep", {"color": COLOURS["tmpc_paper"]}),
        "truly_inactive": ("rows inactive at the optimum (card)", {"color": COLOURS["ideal"]}),
        "paper": ("paper (Fig. 3)", PAPER_STYLE),
    }
    present = {k: v for k, v in columns.items() if k in values and values[k].notna().any()}
    figure, axis = plt.subplots(figsize=(7.5, 4.2))
    positions = np.arange(len(values), dtype=float)
    width = 0.8 / max(len(present), 1)
    for k, (column, (label, style)) in enumerate(present.items()):
        heights = values[column].to_numpy(dtype=float)
        shown = np.where(np.isfinite(heights), heights, 0.0)
        bars = axis.bar(
            positions - 0.4 + width * (k + 0.5), shown, width * 0.92, label=label, **style
        )
        label_bars(axis, bars, [f"{h:.1f}" if np.isfinite(h) else "" for h in heights], 7)
    axis.set_xticks(positions, [ROBOT_LABELS.get(r, r) for r in values["robot"]])
    axis.set_ylim(0, 125)
    axis.set_ylabel("% of constraint rows removed")
    axis.grid(True, axis="y", alpha=0.3)
    axis.legend(fontsize=7, ncols=2, loc="upper left")
    axis.set_title("Reduction of inactive constraints: ours vs the paper's Fig. 3", fontsize=10)
    figure.tight_layout()
    return figure


def _panel(axis: Any, block: pd.DataFrame, metric: str, label_metric: str | None) -> None:
    """Grouped bars of ``metric`` (%) per robot × model; text: ``label_metric`` (%)."""
    robots = ordered(block["robot"], ROBOTS)
    models = [m for m in (*MODELS, *NAIVE_MODELS) if m in set(block["model"])]
    names = {**MODELS, **NAIVE_MODELS}
    colours = pyplot().get_cmap("tab10")
    width = 0.84 / max(len(models), 1)
    positions = np.arange(len(robots), dtype=float)
    table = block.set_index(["robot", "model"])
    for k, model in enumerate(models):
        keys = [(r, model) for r in robots]
        values = np.array([100 * table[metric].get(key, np.nan) for key in keys], dtype=float)
        style: dict[str, Any] = {"color": colours(k)}
        if model in NAIVE_MODELS:
            style = {"color": "0.8", "edgecolor": "0.4", "hatch": ".." if k % 2 else "xx"}
        offsets = positions - 0.42 + width * (k + 0.5)
        bars = axis.bar(offsets, np.nan_to_num(values), width * 0.92, label=names[model], **style)
        if label_metric is not None:
            texts = [100 * table[label_metric].get(key, np.nan) for key in keys]
            label_bars(axis, bars, [f"r {t:.0f}%" if np.isfinite(t) else "" for t in texts], 6)
        reference = [paper.ACCURACY.get(model, {}).get(r, np.nan) for r in robots]
        if metric == "exact_accuracy" and np.isfinite(reference).any():
            axis.plot(offsets, reference, "D", color=COLOURS["paper"], markersize=5)
    axis.set_xticks(positions, [ROBOT_LABELS.get(r, r) for r in robots])
    axis.set_ylim(0, 130)
    axis.grid(True, axis="y", alpha=0.3)


def accuracy_figure(accuracy: pd.DataFrame) -> Any:
    """Fig. 6 from ``accuracy.csv`` (see the module docstring for the two definitions)."""
    plt = pyplot()
    test = accuracy[accuracy["split"].astype(str) == "test"] if "split" in accuracy else accuracy
    kinds = test["threshold_kind"].astype(str)
    figure, (left, right) = plt.subplots(1, 2, figsize=(13, 4.8))
    exact = test[kinds == "0.5"] if (kinds == "0.5").any() else test[kinds == kinds.iloc[0]]
    _panel(left, exact, "exact_accuracy", None)
    left.plot([], [], "D", color=COLOURS["paper"], label="paper (Fig. 6)")
    left.set_ylabel("% of test problems with the exact active set")
    left.set_title(
        f"(a) exact active-set accuracy, threshold {exact['threshold_kind'].iloc[0]} "
        "(the paper's metric)",
        fontsize=9,
    )
    left.legend(fontsize=7, ncols=3, loc="upper left")
    covered = test[kinds == "coverage"]
    if len(covered):
        _panel(right, covered, "coverage", "reduction")
        right.set_title(
            "(b) coverage (predicted ⊇ true active set: reduced QP exact) at the validation "
            "coverage threshold; labels r: reduction",
            fontsize=9,
        )
    else:
        right.text(0.5, 0.5, "no coverage-threshold rows in accuracy.csv", ha="center")
    right.set_ylabel("% of test problems covered")
    figure.suptitle("Active-constraint prediction on the test split: ours vs the paper's Fig. 6")
    figure.tight_layout()
    return figure
