"""Report sections 2 and 3: reduction of inactive constraints (Fig. 3) and accuracy (Fig. 6).

Inputs: ``accuracy.csv`` (:mod:`tmpc.learn.metrics`), ``speedups.csv`` and
the dataset cards; the paper's numbers from :data:`tmpc.paper.REDUCTION` and
:data:`tmpc.paper.ACCURACY`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.outputs.figures import stem
from tmpc.outputs.figures.learning import reduction_values
from tmpc.outputs.report.context import ReportContext, number, pct, table
from tmpc.outputs.schemas import MODELS, NAIVE_MODELS, ROBOT_LABELS, ROBOTS, ordered

__all__ = ["accuracy_section", "reduction_section", "test_rows"]


def reduction_section(ctx: ReportContext) -> list[str]:
    """Section 2: ours beside the paper's Fig. 3, with the bound an exact prediction reaches."""
    lines = ["## 2. Reduction of inactive constraints (the paper's Fig. 3)", ""]
    values = reduction_values(ctx.csv("accuracy.csv"), ctx.csv("speedups.csv"), ctx.cards)
    if not len(values):
        return lines + ctx.missing("accuracy.csv", "tmpc train")
    rows = []
    for _, row in values.iterrows():
        ours = row.get("predicted", np.nan)
        rows.append(
            [row["robot"], pct(ours, True), pct(row.get("sweep", np.nan), True),
             pct(row.get("truly_inactive", np.nan), True), pct(row["paper"], True),
             number(ours - row["paper"], 3) if np.isfinite(ours) else "–"]
        )  # fmt: skip
    lines += [
        *ctx.figure(stem("reduction"), "reduction of inactive constraints"),
        "Percent of the QP's inequality rows removed before the reduced solve: predicted by the "
        "transformer at its coverage threshold (test split, `accuracy.csv`), removed in the sweep "
        "(`speedups.csv`), the rows truly inactive at the optimum (dataset card: the most an "
        "exact prediction can remove), and the paper's:",
        "",
        *table(
            ["robot", "ours (predicted)", "ours (sweep)", "truly inactive", "paper",
             "ours − paper [points]"],
            rows,
            "l",
        ),
    ]  # fmt: skip
    return lines + _reduction_reasons(ctx)


def _reduction_reasons(ctx: ReportContext) -> list[str]:
    cells = []
    for robot in ordered(ctx.cards, ROBOTS):
        stats = ctx.cards[robot].get("active_sets", {})
        rows = ctx.cards[robot].get("problem", {}).get("n_rows")
        if "mean_active" in stats and rows:
            cells.append(
                f"{robot} {number(stats['mean_active'])} of {rows} rows active on average "
                f"({pct(stats.get('fraction_empty'))} of the problems with none)"
            )
    if not cells:
        return []
    return [
        "Why the numbers differ: the reduction an exact prediction reaches is the share of rows "
        "inactive at the optimum, a property of the problem and of the distribution θ is drawn "
        "from, not of the model — " + "; ".join(cells) + ". A predictor tuned to *cover* the "
        "active set (so that the reduced QP is exact) keeps a few extra rows and stays just "
        "below that bound. The paper does not publish its problems or its sampling "
        "distributions (its Upkie is undefined, section 6), so its percentages are not "
        "comparable row for row.",
        "",
    ]


def test_rows(accuracy: pd.DataFrame) -> pd.DataFrame:
    """The test-split rows of ``accuracy.csv`` (all rows when it has no ``split`` column)."""
    if "split" in accuracy.columns:
        return accuracy[accuracy["split"].astype(str) == "test"]
    return accuracy


def _accuracy_table(block: pd.DataFrame, robot: str) -> list[str]:
    by_kind = {str(k): g.set_index("model") for k, g in block.groupby("threshold_kind")}
    half, cover = by_kind.get("0.5"), by_kind.get("coverage")
    rows = []
    for model in [m for m in (*MODELS, *NAIVE_MODELS) if m in set(block["model"])]:

        def value(frame: pd.DataFrame | None, column: str, m: str = model) -> float:
            if frame is None or m not in frame.index or column not in frame.columns:
                return np.nan
            return float(frame.loc[m, column])

        rows.append(
            [model, pct(value(half, "exact_accuracy")),
             pct(paper.ACCURACY.get(model, {}).get(robot, np.nan), True),
             pct(value(cover, "exact_accuracy")), pct(value(cover, "coverage")),
             pct(value(cover, "reduction")), pct(value(half, "row_accuracy")),
             number(value(half, "f1"))]
        )  # fmt: skip
    return table(
        ["model", "exact @0.5", "paper", "exact @cov", "coverage @cov", "reduction @cov",
         "row accuracy @0.5", "F1 @0.5"],
        rows,
        "l",
    )  # fmt: skip


def accuracy_section(ctx: ReportContext) -> list[str]:
    """Section 3: the six models beside the paper's Fig. 6, and what "accuracy" means."""
    lines = ["## 3. Accuracy of active-constraint prediction (the paper's Fig. 6)", ""]
    accuracy = ctx.csv("accuracy.csv")
    if accuracy is None:
        return lines + ctx.missing("accuracy.csv", "tmpc train")
    test = test_rows(accuracy)
    lines += [
        *ctx.figure(stem("accuracy"), "accuracy of the six models"),
        "All on the test split of the paper's 80/20 protocol. *exact*: the fraction of test "
        "problems whose predicted active set equals the true one; *coverage*: the fraction "
        "whose predicted set contains the true one (then the reduced QP has the full QP's "
        "optimum, Lemma 1); *reduction*: the mean share of rows removed; *@0.5*: rows with "
        "probability ≥ 0.5 predicted active; *@cov*: the threshold chosen on the validation "
        "split to cover the target share of it (what the pipeline uses).",
        "",
    ]
    for robot in ordered(test["robot"], ROBOTS):
        lines += [f"**{ROBOT_LABELS.get(robot, robot)}**", ""]
        lines += _accuracy_table(test[test["robot"] == robot], robot)
    return lines + _accuracy_reasons(test)


def _accuracy_reasons(test: pd.DataFrame) -> list[str]:
    half = test[test["threshold_kind"].astype(str) == "0.5"]
    half = half.assign(_order=half["robot"].map({r: i for i, r in enumerate(ROBOTS)}))
    half = half.sort_values(["_order", "model"], kind="stable")
    lines = [
        'How "accuracy" is defined matters more than the model. The paper plots a '
        '"percentage accuracy for inactive constraint removal" without defining it; we read it '
        "as exact-set accuracy, the strictest reading."
    ]
    learned = half[half["model"].isin(list(MODELS))]
    if len(learned) and "row_accuracy" in learned:
        lines.append(
            f" Per-row accuracy cannot be what it plots: here it is between "
            f"{pct(learned['row_accuracy'].min())} and {pct(learned['row_accuracy'].max())} for "
            "every model, because most rows are inactive in every problem."
        )
    naive = half[half["model"] == "all_inactive"]
    if len(naive):
        cells = [f"{r['robot']} {pct(r['exact_accuracy'])}" for _, r in naive.iterrows()]
        lines.append(
            " Exact accuracy also rewards easy datasets: predicting *no* active row is exactly "
            "right on every problem whose optimum is unconstrained — " + ", ".join(cells) + "."
        )
    lines.append(
        " Neither number says whether the reduced QP is exact; coverage does, and a coverage "
        "threshold trades a little reduction for it. The pipeline's correctness never depends on "
        "either: every answer is verified against all rows and repaired or re-solved."
    )
    transformer = half[half["model"] == "transformer"]
    reference = paper.ACCURACY["transformer"]
    gaps = [
        f"{r['robot']} {pct(r['exact_accuracy'])} vs "
        f"{pct(reference.get(str(r['robot']), np.nan), True)}"
        for _, r in transformer.iterrows()
    ]
    if gaps:
        lines.append(" Transformer, ours vs the paper's: " + "; ".join(gaps) + ".")
    return ["".join(lines), ""]
