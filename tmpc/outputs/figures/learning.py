"""The paper's Fig. 3 (reduction of inactive constraints) and Fig. 6 (accuracy of the models).

Fig. 3, per robot, in % of the QP's rows removed before the reduced solve,
on the headline protocol (``closed_loop`` rows when the CSVs have a
``protocol`` column; a CSV without one counts as ``iid``): ours as predicted
by the transformer at its coverage threshold on the test split
(``accuracy.csv``) and/or as kept in the sweep (``speedups.csv``), the rows
truly inactive at the optimum (the dataset card of that protocol: the most an
exact prediction can remove), and the paper's value (hatched).

Fig. 6 has one row of panels per protocol (closed loop first), all on the
test split, for the six models and the naive predictors beside them
(``all_inactive``, ``most_frequent``, ``previous_shifted``: grey, hatched):

* **(a) exact active-set accuracy at the threshold 0.5** — the fraction of
  test problems whose predicted active set equals the true one, the paper's
  metric; the paper's values (red diamonds) on the headline protocol's row;
* **(b) the same on the test problems with at least one active row**
  (``exact_accuracy_nonempty``; their share under each robot), where an
  always-empty prediction scores 0 — drawn when ``accuracy.csv`` has it;
* **(c) reduction at the coverage threshold** — the % of rows removed when
  the threshold is the one chosen on the validation split for coverage
  (predicted ⊇ true active set, so that the reduced QP is exact by the
  paper's Lemma 1); labels: the coverage reached on the test split.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.outputs.figures.catalog import Planned, Tables, protocol_label, stem
from tmpc.outputs.figures.style import COLOURS, PAPER_STYLE, label_bars, pyplot
from tmpc.outputs.schemas import (
    MODELS,
    NAIVE_MODELS,
    PROTOCOL_LABELS,
    ROBOT_LABELS,
    ROBOTS,
    headline,
    ordered,
    with_protocol,
)

__all__ = ["accuracy_figure", "plan", "reduction_figure", "reduction_values"]

#: Hatching of each naive predictor's bars.
_NAIVE_HATCH = {"all_inactive": "xx", "most_frequent": "..", "previous_shifted": "//"}


def reduction_values(
    accuracy: pd.DataFrame | None,
    speedups: pd.DataFrame | None,
    cards: dict[str, dict[str, Any]],
    protocol: str | None = None,
) -> pd.DataFrame:
    """Per robot: the reductions (%) of Fig. 3, one column per source (NaN where absent).

    ``accuracy`` and ``speedups`` are read on ``protocol`` (default: each on its
    headline protocol, :func:`~tmpc.outputs.schemas.headline`); ``cards``
    should be that protocol's.
    """
    accuracy, speedups = (_on(frame, protocol) for frame in (accuracy, speedups))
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


def _on(frame: pd.DataFrame | None, protocol: str | None) -> pd.DataFrame | None:
    """The rows of ``protocol`` (of the headline protocol when ``None``)."""
    if frame is None:
        return None
    if protocol is None:
        return headline(frame)[0]
    frame = with_protocol(frame)
    return frame[frame["protocol"] == protocol]


def reduction_figure(values: pd.DataFrame, protocol: str | None = None) -> Any:
    """Fig. 3 from :func:`reduction_values` (``protocol``: theirs, for the title)."""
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
    where = f", {protocol_label(protocol)}" if protocol else ""
    axis.set_title(
        f"Reduction of inactive constraints{where}: ours vs the paper's Fig. 3", fontsize=10
    )
    figure.tight_layout()
    return figure


#: Fig. 6's panels: metric column, threshold kind of its rows, title, y label.
_PANELS = (
    ("exact_accuracy", "0.5", "(a) exact active-set accuracy, threshold 0.5 (the paper's metric)",
     "% of test problems, exact set"),
    ("exact_accuracy_nonempty", "0.5", "(b) exact accuracy on problems with ≥ 1 active row",
     "% of those test problems, exact set"),
    ("reduction", "coverage", "(c) reduction at the coverage threshold (labels: coverage %)",
     "% of rows removed"),
)  # fmt: skip


def _models(block: pd.DataFrame) -> list[str]:
    """The models of ``block``: the paper's six, then the naive predictors."""
    present = set(block["model"].astype(str))
    return [m for m in (*MODELS, *NAIVE_MODELS) if m in present]


def _style(model: str, k: int) -> dict[str, Any]:
    if model in NAIVE_MODELS:
        return {"color": "0.85", "edgecolor": "0.35", "hatch": _NAIVE_HATCH.get(model, "--")}
    return {"color": pyplot().get_cmap("tab10")(k)}


def _panel(axis: Any, block: pd.DataFrame, models: list[str], metric: str, paper_row: bool) -> None:
    """Grouped bars of ``metric`` (%) per robot × model (labels: coverage for reductions)."""
    robots = ordered(block["robot"], ROBOTS)
    names = {**MODELS, **NAIVE_MODELS}
    width = 0.84 / max(len(models), 1)
    positions = np.arange(len(robots), dtype=float)
    table = block.set_index(["robot", "model"])
    for k, model in enumerate(models):
        keys = [(r, model) for r in robots]
        values = np.array([100 * table[metric].get(key, np.nan) for key in keys], dtype=float)
        offsets = positions - 0.42 + width * (k + 0.5)
        bars = axis.bar(
            offsets, np.nan_to_num(values), width * 0.92, label=names[model], **_style(model, k)
        )
        if metric == "reduction":
            texts = [100 * table["coverage"].get(key, np.nan) for key in keys]
            label_bars(axis, bars, [f"{t:.0f}" if np.isfinite(t) else "" for t in texts], 5.5)
        reference = [paper.ACCURACY.get(model, {}).get(r, np.nan) for r in robots]
        if metric == "exact_accuracy" and paper_row and np.isfinite(reference).any():
            axis.plot(offsets, reference, "D", color=COLOURS["paper"], markersize=4.5,
                      markerfacecolor="white", markeredgewidth=1.2, label="_paper")  # fmt: skip
    axis.set_xticks(positions, [_robot_tick(block, r, metric) for r in robots], fontsize=8)
    axis.set_ylim(0, 112 if metric == "reduction" else 105)
    axis.grid(True, axis="y", alpha=0.3)


def _robot_tick(block: pd.DataFrame, robot: str, metric: str) -> str:
    """The robot's name; for the non-empty panel with the share of such test problems."""
    name = ROBOT_LABELS.get(robot, robot).split(" (")[0]
    if metric != "exact_accuracy_nonempty" or "share_nonempty" not in block.columns:
        return name
    share = block.loc[block["robot"] == robot, "share_nonempty"].dropna()
    return f"{name}\n({100 * float(share.iloc[0]):.0f}% of test)" if len(share) else name


def _test_rows(accuracy: pd.DataFrame) -> pd.DataFrame:
    frame = with_protocol(accuracy)
    if "split" in frame.columns:
        frame = frame[frame["split"].astype(str) == "test"]
    return frame.assign(threshold_kind=frame["threshold_kind"].astype(str))


def accuracy_figure(accuracy: pd.DataFrame) -> Any:
    """Fig. 6 from ``accuracy.csv``: a row of panels per protocol (see the module docstring)."""
    plt = pyplot()
    test = _test_rows(accuracy)
    protocols = ordered(test["protocol"], tuple(PROTOCOL_LABELS))
    panels = [p for p in _PANELS if p[0] in test.columns and test[p[0]].notna().any()]
    models = _models(test)
    figure, axes = plt.subplots(
        len(protocols), len(panels), figsize=(5.6 * len(panels), 3.6 * len(protocols) + 0.9),
        squeeze=False,
    )  # fmt: skip
    for row, protocol in enumerate(protocols):
        block = test[test["protocol"] == protocol]
        for axis, (metric, kind, title, ylabel) in zip(axes[row], panels, strict=True):
            rows = block[block["threshold_kind"] == kind]
            if not len(rows):
                axis.text(
                    0.5, 0.5, f"no threshold-{kind} rows", ha="center", transform=axis.transAxes
                )
                continue
            _panel(axis, rows, models, metric, paper_row=row == 0)
            axis.set_title(f"{title}\n{PROTOCOL_LABELS.get(protocol, protocol)}", fontsize=8.5)
            axis.set_ylabel(ylabel, fontsize=8)
    handles, labels = _legend_entries(axes)
    figure.legend(handles, labels, loc="lower center", ncols=min(len(labels), 10), fontsize=7.5,
                  bbox_to_anchor=(0.5, 0.0), frameon=False)  # fmt: skip
    figure.suptitle("Active-constraint prediction on the test split: ours vs the paper's Fig. 6")
    figure.tight_layout(rect=(0, 0.06, 1, 1))
    return figure


def _legend_entries(axes: Any) -> tuple[list[Any], list[str]]:
    """One legend entry per model (and the paper's diamonds), from every panel."""
    entries: dict[str, Any] = {}
    for axis in axes.flat:
        for handle, label in zip(*axis.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
        for line in axis.get_lines():
            if line.get_label() == "_paper":
                entries.setdefault("paper (Fig. 6, closed-loop tasks)", line)
    return list(entries.values()), list(entries)


def plan(tables: Tables) -> list[Planned]:
    """Fig. 3 (``accuracy.csv`` / ``speedups.csv`` / cards) and Fig. 6 (``accuracy.csv``)."""
    accuracy, speedups = tables("accuracy.csv"), tables("speedups.csv")
    source = accuracy if accuracy is not None else speedups
    protocol = headline(source)[1] if source is not None else None
    cards = tables.inputs.cards(protocol=protocol) if protocol else {}
    if not cards and protocol in (None, "iid"):
        cards = tables.inputs.cards()
    values = reduction_values(accuracy, speedups, cards, protocol)
    planned = []
    if len(values) and values.drop(columns=["robot", "paper"]).notna().any().any():
        planned.append(Planned(stem("reduction"), partial(reduction_figure, values, protocol)))
    else:
        note = ("skipped Fig. 3 (reduction): no accuracy.csv, speedups.csv or dataset cards "
                f"in {tables.inputs.results} / {tables.inputs.data}")  # fmt: skip
        planned.append(Planned(stem("reduction"), note=note))
    if accuracy is None:
        note = f"skipped Fig. 6 (accuracy): {tables.missing('accuracy.csv')}"
        planned.append(Planned(stem("accuracy"), note=note))
    else:
        planned.append(Planned(stem("accuracy"), partial(accuracy_figure, accuracy)))
    return planned
