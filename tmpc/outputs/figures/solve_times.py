r"""The paper's Fig. 1, 4 and 5 (time per solver alone vs with TransformerMPC) and the breakdown.

Each timing figure has two panels for one robot, times in milliseconds on a
log axis (our machine and the paper's differ, so ratios are what compare):

* **(a) the paper's accounting** — solver time only. The paper's two bars per
  solver (hatched: alone, with TransformerMPC) beside ours: the backend alone
  on the full QP (``mean_full_solver_only``: adapter setup + solve) and
  ``tmpc_paper``, the mean of :math:`t_{RMPC} + (1-\mathbb{1}_{accepted})\,t_{MPC}`,
  i.e. :math:`\alpha t_{RMPC} + (1-\alpha)(t_{RMPC}+t_{MPC})`. Labels: speedups.
* **(b) end to end** — what a controller pays per step: ``full`` (build the QP
  for θ + solve), ``full_warm``, ``tmpc`` (inference + build + reduced solve +
  verification + repair/full), ``oracle`` (true active set: the bound of any
  predictor) and ``kkt`` (analytic path), with their speedups over ``full``;
  the paper's TransformerMPC time is marked (red diamond) for scale.

The breakdown figure stacks the mean time of each stage of ``tmpc`` per
robot × solver (inference, build, reduced solve, verify, repair, full
fallback), divided by the mean ``full`` time (1 = the full solve).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.style import COLOURS, PAPER_STYLE, label_bars, pyplot
from tmpc.outputs.schemas import PAPER_FIGURE, ROBOT_LABELS, SOLVERS, ordered

__all__ = ["STAGES", "breakdown_figure", "speedup_label", "timing_figure"]

#: Stages of one TransformerMPC solve (``sweep.csv`` columns) and their legend names.
STAGES: dict[str, str] = {
    "t_inference": "inference",
    "t_build": "build QP",
    "t_solve": "reduced solve",
    "t_verify": "verify",
    "t_polish": "polish",
    "t_repair": "repair",
    "t_full": "full fallback",
}
_MS = 1e3
_TMPC_LABEL = "TransformerMPC end to end"


@dataclass(frozen=True)
class _Series:
    """One bar per solver: legend label, values (ms), bar style, text above each bar."""

    label: str
    values: np.ndarray
    style: dict[str, Any]
    texts: list[str]


def speedup_label(value: float) -> str:
    """``"3.11×"`` (one decimal from 10× on), empty for a missing value."""
    if value is None or not np.isfinite(value):
        return ""
    return f"{value:.1f}×" if value >= 10 else f"{value:.2f}×"


def _column(block: pd.DataFrame, name: str, scale: float = _MS) -> np.ndarray:
    if name not in block.columns:
        return np.full(len(block), np.nan)
    return block[name].to_numpy(dtype=float) * scale


def _speedups(block: pd.DataFrame, name: str) -> list[str]:
    return [speedup_label(v) for v in _column(block, name, 1.0)]


def _paper_series(block: pd.DataFrame) -> list[_Series]:
    series = []
    if "paper_mean_full" in block.columns:
        series.append(
            _Series(
                "paper: solver alone",
                _column(block, "paper_mean_full"),
                {**PAPER_STYLE, "edgecolor": COLOURS["full"]},
                [""] * len(block),
            )
        )
        series.append(
            _Series(
                "paper: with TransformerMPC",
                _column(block, "paper_mean_tmpc"),
                {**PAPER_STYLE},
                _speedups(block, "paper_speedup"),
            )
        )
    return series


def _accounting_series(block: pd.DataFrame) -> list[_Series]:
    ours = [
        _Series(
            "ours: solver alone (full QP)",
            _column(block, "mean_full_solver_only"),
            {"color": COLOURS["full"]},
            [""] * len(block),
        ),
        _Series(
            "ours: paper's formula (tmpc_paper)",
            _column(block, "mean_tmpc_paper"),
            {"color": COLOURS["tmpc_paper"]},
            _speedups(block, "speedup_tmpc_paper"),
        ),
    ]
    return _paper_series(block) + ours


def _end_to_end_series(block: pd.DataFrame) -> list[_Series]:
    names = {
        "full": "full (build + solve)",
        "full_warm": "full, solver's warm start",
        "full_hot": "full, persistent workspace",
        "tmpc": _TMPC_LABEL,
        "oracle": "oracle active set (bound)",
        "kkt": "analytic KKT path",
        "kkt_hot": "analytic, hot fallback",
    }
    series = []
    for method, label in names.items():
        if f"mean_{method}" not in block.columns:
            continue
        texts = [""] * len(block) if method == "full" else _speedups(block, f"speedup_{method}")
        series.append(
            _Series(label, _column(block, f"mean_{method}"), {"color": COLOURS[method]}, texts)
        )
    return series


def _present(series: list[_Series]) -> list[_Series]:
    """The series with at least one finite value (a method the CSV lacks is not drawn)."""
    return [item for item in series if np.isfinite(item.values).any()]


def _offsets(groups: int, count: int, k: int) -> tuple[np.ndarray, float]:
    """x of the ``k``-th of ``count`` bars in each of ``groups`` groups, and the bar width."""
    width = 0.84 / max(count, 1)
    return np.arange(groups, dtype=float) - 0.42 + width * (k + 0.5), width


def _draw_groups(axis: Any, solvers: Sequence[str], series: list[_Series]) -> None:
    positions = np.arange(len(solvers), dtype=float)
    for k, item in enumerate(series):
        offsets, width = _offsets(len(solvers), len(series), k)
        heights = np.where(np.isfinite(item.values), item.values, 0.0)
        bars = axis.bar(offsets, heights, width * 0.92, label=item.label, **item.style)
        label_bars(
            axis, bars, [t if h > 0 else "" for t, h in zip(item.texts, heights, strict=True)]
        )
    axis.set_xticks(positions, list(solvers))
    axis.set_yscale("log")
    axis.grid(True, axis="y", which="both", alpha=0.3)
    axis.set_ylabel("mean time per QP [ms] (log)")
    axis.legend(fontsize=7, ncols=3, loc="upper left")
    _headroom(axis)


def _headroom(axis: Any) -> None:
    """Room above the tallest bar for its label and below the legend."""
    low, high = axis.get_ylim()
    axis.set_ylim(low, high * 12)


def timing_figure(speedups: pd.DataFrame, robot: str) -> Any:
    """Fig. 1 / 4 / 5 of the paper for ``robot`` from ``speedups.csv`` (see module docstring)."""
    plt = pyplot()
    block = speedups[speedups["robot"] == robot]
    order = ordered(block["solver"], SOLVERS)
    block = block.set_index("solver").loc[order].reset_index()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(11, 8.5))
    _draw_groups(top, order, _present(_accounting_series(block)))
    top.set_title(
        "(a) the paper's accounting: solver time only, "
        r"$\alpha t_{RMPC} + (1-\alpha)(t_{RMPC}+t_{MPC})$ (labels: speedup)",
        fontsize=9,
    )
    end_to_end = _present(_end_to_end_series(block))
    _draw_groups(bottom, order, end_to_end)
    labels = [item.label for item in end_to_end]
    if "paper_mean_tmpc" in block.columns and _TMPC_LABEL in labels:
        x, _ = _offsets(len(order), len(end_to_end), labels.index(_TMPC_LABEL))
        bottom.plot(
            x,
            _column(block, "paper_mean_tmpc"),
            "D",
            color=COLOURS["paper"],
            markersize=5,
            label="paper: with TransformerMPC",
        )
        bottom.legend(fontsize=7, ncols=3, loc="upper left")
    bottom.set_title(
        "(b) end to end per QP: inference + build + solve + verify + repair/full "
        "(labels: speedup over full)",
        fontsize=9,
    )
    n = int(block["n"].max()) if "n" in block.columns else 0
    figure.suptitle(
        f"{ROBOT_LABELS.get(robot, robot)}: mean over {n} test problems, ours vs the paper's "
        f"Fig. {PAPER_FIGURE.get(robot, '?')} (hatched)"
    )
    figure.tight_layout()
    return figure


def breakdown_figure(sweep: pd.DataFrame) -> Any:
    """Mean seconds per stage of TransformerMPC over the mean full time, per robot and solver.

    Bars are stacked stage means divided by the mean ``full`` time of the same
    robot × solver, so 1 (the dashed line) is the full solve and a bar's
    height is the inverse of the end-to-end speedup.
    """
    plt = pyplot()
    tmpc = sweep[sweep["method"] == "tmpc"]
    robots = ordered(tmpc["robot"], tuple(ROBOT_LABELS))
    figure, axes = plt.subplots(1, len(robots), figsize=(4.6 * len(robots), 4.2), squeeze=False)
    colours = plt.get_cmap("tab10")
    for axis, robot in zip(axes[0], robots, strict=True):
        block = tmpc[tmpc["robot"] == robot]
        solvers = ordered(block["solver"], SOLVERS)
        full = sweep[(sweep["robot"] == robot) & (sweep["method"] == "full")]
        scale = full.groupby("solver")["time"].mean().reindex(solvers).to_numpy()
        means = block.groupby("solver")[[s for s in STAGES if s in block.columns]].mean()
        means = means.reindex(solvers).fillna(0.0)
        bottom = np.zeros(len(solvers))
        for k, (stage, label) in enumerate(STAGES.items()):
            if stage not in means.columns:
                continue
            values = means[stage].to_numpy() / scale
            axis.bar(solvers, values, 0.7, bottom=bottom, label=label, color=colours(k))
            bottom += values
        axis.axhline(1.0, color="k", linestyle="--", linewidth=1, label="full solve (= 1)")
        axis.set_title(ROBOT_LABELS.get(robot, robot), fontsize=9)
        axis.set_ylabel("mean time / mean full time")
        axis.tick_params(axis="x", labelrotation=45)
        axis.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    figure.suptitle("Where TransformerMPC's time goes, relative to the full solve (sweep)")
    figure.tight_layout()
    return figure
