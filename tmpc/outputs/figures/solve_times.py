r"""The paper's Fig. 1, 4 and 5 (time per solver alone vs with TransformerMPC) and the breakdown.

All of them show the headline protocol (``closed_loop`` rows when the CSV has a
``protocol`` column; a CSV without one counts as ``iid``).

Each timing figure has two panels for one robot, mean times in milliseconds
on a log axis (our machine and the paper's differ, so ratios are what
compare); the speedups are written under each solver's name, and the legend
sits beside the axes:

* **(a) the paper's accounting** — solver time only. Bars: the backend alone
  on the full QP (``mean_full_solver_only``: adapter setup + solve) and
  ``tmpc_paper``, the mean of :math:`t_{RMPC} + (1-\mathbb{1}_{accepted})\,t_{MPC}`,
  i.e. :math:`\alpha t_{RMPC} + (1-\alpha)(t_{RMPC}+t_{MPC})`. The paper's two
  values per solver are horizontal marks across the matching bar (black:
  alone, red: with TransformerMPC). Under the names: our speedup, the paper's
  and, when ``accounting.csv`` (``tmpc bench accounting``) is given, the
  ceiling of this accounting (``speedup_ceiling``: the oracle, true active
  set) on the condensed and the sparse QP: what no predictor can exceed.
* **(b) end to end** — what a controller pays per step: ``full`` (build the QP
  for θ + solve), ``tmpc`` (inference + build + reduced solve + verification +
  repair/full), the faster of the analytic variants (``kkt``, ``kkt_hot``:
  named under the solver) and ``oracle`` (true active set: the bound of any
  predictor). Under the names: their speedups over ``full``.

The breakdown figure stacks the mean time of each stage of ``tmpc`` per
robot × solver (inference, build, reduced solve, verify, repair, full
fallback), divided by the mean ``full`` time (1 = the full solve).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.catalog import Planned, Tables, protocol_label, stem
from tmpc.outputs.figures.style import COLOURS, legend_outside, pyplot
from tmpc.outputs.schemas import PAPER_FIGURE, ROBOT_LABELS, ROBOTS, SOLVERS, headline, ordered

__all__ = ["STAGES", "breakdown_figure", "plan", "speedup_label", "timing_figure"]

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
#: The analytic variants of TransformerMPC (paper Section III-D) and their short names.
ANALYTIC: dict[str, str] = {"kkt": "kkt", "kkt_hot": "kkt hot"}
_MS = 1e3


@dataclass(frozen=True)
class _Series:
    """One bar per solver: legend label, values (ms), bar style."""

    label: str
    values: np.ndarray
    style: dict[str, Any]


def speedup_label(value: float) -> str:
    """``"3.11×"`` (one decimal from 10× on), empty for a missing value."""
    if value is None or not np.isfinite(value):
        return ""
    return f"{value:.1f}×" if value >= 10 else f"{value:.2f}×"


def _named(name: str, value: float) -> str:
    """``"tmpc 1.37×"``; empty for a missing value."""
    label = speedup_label(value)
    return f"{name} {label}" if label else ""


def _column(block: pd.DataFrame, name: str, scale: float = _MS) -> np.ndarray:
    if name not in block.columns:
        return np.full(len(block), np.nan)
    return block[name].to_numpy(dtype=float) * scale


def _accounting_series(block: pd.DataFrame) -> list[_Series]:
    return [
        _Series("ours: solver alone (full QP)", _column(block, "mean_full_solver_only"),
                {"color": COLOURS["full"]}),
        _Series("ours: with TransformerMPC (paper's formula)", _column(block, "mean_tmpc_paper"),
                {"color": COLOURS["tmpc_paper"]}),
    ]  # fmt: skip


def _best_analytic(block: pd.DataFrame) -> tuple[np.ndarray, list[str]]:
    """Per solver: the mean time (ms) of the faster analytic variant, and its short name."""
    columns = [m for m in ANALYTIC if f"mean_{m}" in block.columns]
    if not columns:
        return np.full(len(block), np.nan), [""] * len(block)
    times = np.column_stack([_column(block, f"mean_{m}") for m in columns])
    finite = np.where(np.isfinite(times), times, np.inf)
    best = np.argmin(finite, axis=1)
    values = finite[np.arange(len(block)), best]
    names = [
        ANALYTIC[columns[k]] if np.isfinite(v) else "" for k, v in zip(best, values, strict=True)
    ]
    return np.where(np.isfinite(values), values, np.nan), names


def _end_to_end_series(block: pd.DataFrame) -> list[_Series]:
    analytic, _ = _best_analytic(block)
    return [
        _Series("full MPC (build + solve)", _column(block, "mean_full"),
                {"color": COLOURS["full"]}),
        _Series("TransformerMPC end to end", _column(block, "mean_tmpc"),
                {"color": COLOURS["tmpc"]}),
        _Series("TransformerMPC, faster analytic variant", analytic, {"color": COLOURS["kkt"]}),
        _Series("oracle active set (bound)", _column(block, "mean_oracle"),
                {"color": COLOURS["oracle"]}),
    ]  # fmt: skip


def _present(series: list[_Series]) -> list[_Series]:
    """The series with at least one finite value (a method the CSV lacks is not drawn)."""
    return [item for item in series if np.isfinite(item.values).any()]


def _offsets(groups: int, count: int, k: int) -> tuple[np.ndarray, float]:
    """x of the ``k``-th of ``count`` bars in each of ``groups`` groups, and the bar width."""
    width = 0.8 / max(count, 1)
    return np.arange(groups, dtype=float) - 0.4 + width * (k + 0.5), width


def _draw_groups(axis: Any, series: list[_Series]) -> dict[str, np.ndarray]:
    """Grouped bars (log y); returns the x of each series' bars by label."""
    positions: dict[str, np.ndarray] = {}
    for k, item in enumerate(series):
        offsets, width = _offsets(len(item.values), len(series), k)
        heights = np.where(np.isfinite(item.values), item.values, 0.0)
        axis.bar(offsets, heights, width * 0.92, label=item.label, **item.style)
        positions[item.label] = offsets
    axis.set_yscale("log")
    axis.grid(True, axis="y", which="both", alpha=0.3)
    axis.set_ylabel("mean time per QP [ms] (log)")
    return positions


def _ticks(axis: Any, solvers: Sequence[str], lines: list[list[str]]) -> None:
    """Solver names with lines of text (speedups) under them."""
    labels = [
        "\n".join([solver, *(t for t in rows if t)])
        for solver, rows in zip(solvers, lines, strict=True)
    ]
    axis.set_xticks(np.arange(len(solvers), dtype=float), labels, fontsize=7.5)


def _paper_marks(axis: Any, block: pd.DataFrame, x: dict[str, np.ndarray], width: float) -> None:
    """The paper's two times as horizontal marks across our matching bars."""
    marks = (
        ("paper_mean_full", "ours: solver alone (full QP)", "k", "paper: solver alone"),
        ("paper_mean_tmpc", "ours: with TransformerMPC (paper's formula)", COLOURS["paper"],
         "paper: with TransformerMPC"),
    )  # fmt: skip
    for column, bar, colour, label in marks:
        values = _column(block, column)
        if bar not in x or not np.isfinite(values).any():
            continue
        axis.hlines(values, x[bar] - width / 2, x[bar] + width / 2, colors=colour,
                    linewidth=2.6, label=label, zorder=3)  # fmt: skip


def _ceilings(accounting: pd.DataFrame | None, robot: str, solvers: list[str]) -> list[list[str]]:
    """Per solver: the oracle's speedup in the paper's accounting, condensed and sparse QP."""
    if accounting is None:
        return [[] for _ in solvers]
    rows = headline(accounting)[0]
    rows = rows[(rows["robot"] == robot) & rows["available"].astype(str).str.lower().eq("true")]
    table = rows.set_index(["solver", "form"])["speedup_ceiling"]
    names = {"condensed": "oracle cond.", "sparse": "oracle sparse"}
    return [
        [_named(name, float(table.get((solver, form), np.nan))) for form, name in names.items()]
        for solver in solvers
    ]


def _accounting_panel(
    axis: Any, block: pd.DataFrame, solvers: list[str], ceilings: list[list[str]]
) -> None:
    series = _present(_accounting_series(block))
    x = _draw_groups(axis, series)
    _paper_marks(axis, block, x, 0.8 / max(len(series), 1) * 0.92)
    ours = [_named("ours", v) for v in _column(block, "speedup_tmpc_paper", 1.0)]
    theirs = [_named("paper", v) for v in _column(block, "paper_speedup", 1.0)]
    lines = [[a, b, *c] for a, b, c in zip(ours, theirs, ceilings, strict=True)]
    _ticks(axis, solvers, lines)
    axis.set_title(
        "(a) the paper's accounting: solver time only, "
        r"$\alpha t_{RMPC} + (1-\alpha)(t_{RMPC}+t_{MPC})$; speedups under the names",
        fontsize=9,
    )
    legend_outside(axis)


def _end_to_end_panel(axis: Any, block: pd.DataFrame, solvers: list[str]) -> None:
    _draw_groups(axis, _present(_end_to_end_series(block)))
    analytic, names = _best_analytic(block)
    rows = [
        [_named("tmpc", s), _named(name, f / a) if name else "", _named("oracle", o)]
        for s, name, f, a, o in zip(_column(block, "speedup_tmpc", 1.0), names,
                                    _column(block, "mean_full"), analytic,
                                    _column(block, "speedup_oracle", 1.0), strict=True)
    ]  # fmt: skip
    _ticks(axis, solvers, rows)
    axis.set_title(
        "(b) end to end per QP: inference + build + solve + verify + repair/full; "
        "speedups over full MPC under the names",
        fontsize=9,
    )
    legend_outside(axis)


def timing_figure(
    speedups: pd.DataFrame, robot: str, accounting: pd.DataFrame | None = None
) -> Any:
    """Fig. 1 / 4 / 5 of the paper for ``robot`` from ``speedups.csv`` and, optionally,
    ``accounting.csv`` (see the module docstring)."""
    plt = pyplot()
    rows, protocol = headline(speedups)
    block = rows[rows["robot"] == robot]
    order = ordered(block["solver"], SOLVERS)
    block = block.set_index("solver").loc[order].reset_index()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(12, 8.8))
    _accounting_panel(top, block, order, _ceilings(accounting, robot, order))
    _end_to_end_panel(bottom, block, order)
    n = int(block["n"].max()) if "n" in block.columns else 0
    figure.suptitle(
        f"{ROBOT_LABELS.get(robot, robot)}, {protocol_label(protocol)}: mean over {n} test "
        f"problems, ours vs the paper's Fig. {PAPER_FIGURE.get(robot, '?')}"
    )
    figure.tight_layout()
    return figure


def plan(tables: Tables) -> list[Planned]:
    """Fig. 1 / 4 / 5 per robot of ``speedups.csv`` (with ``accounting.csv``, optional) and
    the breakdown of ``sweep.csv``."""
    speedups, sweep = tables("speedups.csv"), tables("sweep.csv")
    accounting = tables("accounting.csv")
    planned = []
    if speedups is None:
        planned.append(Planned("fig1/4/5", note=f"skipped Fig. 1/4/5 (timings): "
                                                f"{tables.missing('speedups.csv')}"))  # fmt: skip
    else:
        for robot in ordered(headline(speedups)[0]["robot"], ROBOTS):
            draw = partial(timing_figure, speedups, robot, accounting)
            planned.append(Planned(stem("times", robot), draw))
    if sweep is None or not (sweep["method"] == "tmpc").any():
        note = f"skipped the time breakdown: {tables.missing('sweep.csv')}"
        planned.append(Planned(stem("breakdown"), note=note))
    else:
        planned.append(Planned(stem("breakdown"), partial(breakdown_figure, sweep)))
    return planned


def breakdown_figure(sweep: pd.DataFrame) -> Any:
    """Mean seconds per stage of TransformerMPC over the mean full time, per robot and solver.

    Bars are stacked stage means divided by the mean ``full`` time of the same
    robot × solver, so 1 (the dashed line) is the full solve and a bar's
    height is the inverse of the end-to-end speedup.
    """
    plt = pyplot()
    sweep, protocol = headline(sweep)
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
        axis.set_ylim(0.0, 1.08 * max(1.0, float(np.nanmax(bottom, initial=1.0))))
    legend_outside(axes[0][-1])
    figure.suptitle(
        f"Where TransformerMPC's time goes, relative to the full solve "
        f"(sweep, {protocol_label(protocol)})"
    )
    figure.tight_layout()
    return figure
