"""Report sections 2 and 3: reduction of inactive constraints (Fig. 3) and accuracy (Fig. 6).

Inputs: ``accuracy.csv`` (:mod:`tmpc.learn.metrics`), ``speedups.csv`` and
the dataset cards; the paper's numbers from :data:`tmpc.paper.REDUCTION` and
:data:`tmpc.paper.ACCURACY`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.outputs.figures.learning import reduction_values
from tmpc.outputs.report.context import ReportContext, number, pct, table
from tmpc.outputs.schemas import MODELS, NAIVE_MODELS, ROBOT_LABELS, ROBOTS, ordered

__all__ = ["ACCURACY_COLUMNS", "accuracy_section", "reduction_section", "scores", "test_rows"]


def reduction_section(ctx: ReportContext) -> list[str]:
    """Section 2: ours beside the paper's Fig. 3 per protocol, with the bound an exact
    prediction reaches."""
    lines = ["## 2. Reduction of inactive constraints (the paper's Fig. 3)", ""]
    rows = []
    for protocol in ctx.protocols() or [ctx.headline]:
        values = reduction_values(
            ctx.frame("accuracy.csv", protocol), ctx.frame("speedups.csv", protocol),
            ctx.cards_of(protocol),
        )  # fmt: skip
        for _, row in values.iterrows():
            ours = row.get("predicted", np.nan)
            gap = number(ours - row["paper"], 3) if np.isfinite(ours) else "–"
            rows.append(
                [ctx.name(protocol), row["robot"], pct(ours, True),
                 pct(row.get("sweep", np.nan), True), pct(row.get("truly_inactive", np.nan), True),
                 pct(row["paper"], True), gap]
            )  # fmt: skip
    if not rows:
        return lines + ctx.missing("accuracy.csv", "tmpc train")
    lines += [
        *ctx.figure_of("reduction", "reduction of inactive constraints"),
        "Percent of the QP's inequality rows removed before the reduced solve, per protocol: "
        "predicted by the transformer at its coverage threshold (test split, `accuracy.csv`), "
        "removed in the sweep (`speedups.csv`), the rows truly inactive at the optimum (dataset "
        "card: the most an exact prediction can remove), and the paper's:",
        "",
        *table(
            ["protocol", "robot", "ours: predicted [%]", "ours: sweep [%]",
             "truly inactive [%]", "paper [%]", "ours − paper [points]"],
            rows,
            "ll",
        ),
    ]  # fmt: skip
    return lines + _reduction_reasons(ctx)


def _reduction_reasons(ctx: ReportContext) -> list[str]:
    cells = []
    for protocol in ctx.protocols() or [ctx.headline]:
        cards = ctx.cards_of(protocol)
        for robot in ordered(cards, ROBOTS):
            stats = cards[robot].get("active_sets", {})
            rows = cards[robot].get("problem", {}).get("n_rows")
            if "mean_active" in stats and rows:
                cells.append(
                    f"{robot} ({ctx.name(protocol)}) {number(stats['mean_active'])} of {rows} "
                    f"rows active on average, {pct(stats.get('fraction_empty'))} of the problems "
                    "with none"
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


def scores(
    accuracy: pd.DataFrame | None, model: str, column: str, kind: str = "0.5"
) -> dict[str, float]:
    """Robot → ``column`` of ``model`` at the threshold ``kind`` on the test split
    (robots without the value left out)."""
    if accuracy is None or column not in accuracy.columns:
        return {}
    rows = test_rows(accuracy)
    rows = rows[(rows["model"] == model) & (rows["threshold_kind"].astype(str) == kind)]
    values = {str(r): float(v) for r, v in zip(rows["robot"], rows[column], strict=True)}
    return {r: values[r] for r in ordered(values, ROBOTS) if np.isfinite(values[r])}


#: Columns of the accuracy tables: heading → (``accuracy.csv`` column, threshold kind).
ACCURACY_COLUMNS: dict[str, tuple[str, str]] = {
    "exact accuracy @0.5": ("exact_accuracy", "0.5"),
    "paper (Fig. 6)": ("", ""),
    "exact accuracy, non-empty sets @0.5": ("exact_accuracy_nonempty", "0.5"),
    "exact accuracy, unseen sets @0.5": ("exact_accuracy_unseen", "0.5"),
    "coverage @cov": ("coverage", "coverage"),
    "reduction @cov": ("reduction", "coverage"),
}


def _accuracy_table(block: pd.DataFrame, robot: str) -> list[str]:
    by_kind = {str(k): g.set_index("model") for k, g in block.groupby("threshold_kind")}
    rows = []
    for model in [m for m in (*MODELS, *NAIVE_MODELS) if m in set(block["model"])]:
        row = [model if model in MODELS else f"{model} (baseline)"]
        for column, kind in ACCURACY_COLUMNS.values():
            frame = by_kind.get(kind)
            if not column:
                row.append(pct(paper.ACCURACY.get(model, {}).get(robot, np.nan), True))
            elif frame is None or model not in frame.index or column not in frame.columns:
                row.append("–")
            else:
                row.append(pct(frame.loc[model, column]))
        rows.append(row)
    return table(["model", *ACCURACY_COLUMNS], rows, "l")


def _shares(block: pd.DataFrame) -> str:
    """The test split's size and the shares of its non-empty and unseen sets."""
    first = block.iloc[0]
    parts = [f"{int(first['instances'])} test problems" if "instances" in block else ""]
    for column, name in (("share_nonempty", "non-empty"), ("share_unseen", "unseen")):
        if column in block and np.isfinite(float(first[column])):
            parts.append(f"{pct(first[column])} {name}")
    return ", ".join(p for p in parts if p)


def _episode_lines(ctx: ReportContext, protocol: str) -> list[str]:
    """How the episode length sets the empty-set share (the closed-loop dataset cards)."""
    cards = ctx.cards_of(protocol)
    parts = []
    for robot in ordered(cards, ROBOTS):
        episodes = cards[robot].get("episodes") or {}
        shares = episodes.get("empty_share_if_steps", {})
        if shares:
            lengths = sorted(shares, key=int)  # JSON keys: a sorted dump orders "10" before "5"
            text = ", ".join(f"{pct(shares[n])} at {n}" for n in lengths)
            parts.append(f"{robot}: {text}")
    if not parts:
        return []
    steps = next(iter(cards.values())).get("episodes", {}).get("episode_steps")
    return [
        f"The episodes are {steps} steps long; the later steps are nearer the target, where no "
        "constraint is active, so the share of empty active sets grows with the episode length "
        "(the share had the episodes been L steps long, from the dataset cards; 'x at L'): "
        + "; ".join(parts)
        + ".",
        "",
    ]


def accuracy_section(ctx: ReportContext) -> list[str]:
    """Section 3: the six models and the naive baselines per protocol, beside the paper's
    Fig. 6, and what "accuracy" means."""
    lines = ["## 3. Accuracy of active-constraint prediction (the paper's Fig. 6)", ""]
    if ctx.csv("accuracy.csv") is None:
        return lines + ctx.missing("accuracy.csv", "tmpc train")
    lines += [
        *ctx.figure_of("accuracy", "accuracy of the six models"),
        "All on the test split (closed loop: split by episode, so no episode is in two "
        "splits). *@0.5*: rows with probability ≥ 0.5 predicted active; *@cov*: the threshold "
        "chosen on the validation split to cover the target share of it (what the controller "
        "uses). *Exact accuracy*: the fraction of test problems whose predicted active set "
        "equals the true one; *non-empty sets*: only the problems with at least one active row; "
        "*unseen sets*: only those whose true active set never occurs in the training split; "
        "*coverage*: the fraction whose predicted set contains the true one (then the reduced "
        "QP has the full QP's optimum, Lemma 1); *reduction*: the mean share of rows removed. "
        "Baselines: *all_inactive* always predicts the empty set, *most_frequent* the training "
        "split's most frequent set, *previous_shifted* (closed loop) the previous step's true "
        "active set shifted by one MPC stage. The paper's column is its Fig. 6, whose "
        "metric it does not define.",
        "",
    ]
    for protocol in ctx.protocols("accuracy.csv"):
        frame = ctx.frame("accuracy.csv", protocol)
        if frame is None:
            continue
        test = test_rows(frame)
        lines += [f"### Accuracy, {ctx.label(protocol, long=True)}", ""]
        for robot in ordered(test["robot"], ROBOTS):
            block = test[test["robot"] == robot]
            lines += [f"**{ROBOT_LABELS.get(robot, robot)}** ({_shares(block)})", ""]
            lines += _accuracy_table(block, robot)
        lines += _episode_lines(ctx, protocol)
        lines += _accuracy_reasons(test) if protocol == ctx.headline else []
    return lines


def _accuracy_reasons(test: pd.DataFrame) -> list[str]:
    half = test[test["threshold_kind"].astype(str) == "0.5"]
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
    naive = scores(test, "all_inactive", "exact_accuracy")
    if naive:
        cells = [f"{robot} {pct(value)}" for robot, value in naive.items()]
        lines.append(
            " Exact accuracy also rewards easy datasets: predicting *no* active row is exactly "
            "right on every problem whose optimum is unconstrained — " + ", ".join(cells) + "."
        )
    lines.append(
        " Neither number says whether the reduced QP is exact; coverage does, and a coverage "
        "threshold trades a little reduction for it. The pipeline's correctness never depends on "
        "either: every answer is verified against all rows and repaired or re-solved."
    )
    ours, reference = scores(test, "transformer", "exact_accuracy"), paper.ACCURACY["transformer"]
    gaps = [
        f"{robot} {pct(value)} vs {pct(reference.get(robot, np.nan), True)}"
        for robot, value in ours.items()
    ]
    if gaps:
        lines.append(" Transformer, ours vs the paper's: " + "; ".join(gaps) + ".")
    return ["".join(lines), ""]
