"""The step benchmark: one certified MPC step, tmpc against the solvers a practitioner calls.

From ``step.csv`` (``tmpc bench step``): one panel per stream, side by side —
closed-loop test episodes, the i.i.d. test split and, when measured, the steps
right after a reference switch (segment ``switch`` of ``closed_loop_switch``).
Per robot one bar per method: its median wall time per step (µs, log axis), with
a whisker up to the 99th percentile. Hatched bars are methods whose answers are
not all certified (TinyMPC's ADMM never is).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.catalog import Planned, Tables, stem
from tmpc.outputs.figures.style import pyplot
from tmpc.outputs.schemas import ROBOT_LABELS, ROBOTS, ordered

__all__ = ["METHODS", "PANELS", "plan", "step_figure"]

#: Methods shown (``step.csv`` ``method``): legend name and colour.
METHODS: dict[str, tuple[str, str]] = {
    "daqp_lean_hot": ("DAQP, lean loop, hot", "#17becf"),
    "daqp_lean_cold": ("DAQP, lean loop, cold", "#7f7f7f"),
    "daqp_hot": ("DAQP, tmpc adapter, hot", "#1f77b4"),
    "qpoases_hot": ("qpOASES, tmpc adapter, hot", "#bcbd22"),
    "tinympc": ("TinyMPC (ADMM, not certified)", "#8c564b"),
    "tmpc_step": ("tmpc step", "#d62728"),
    "tmpc_step_transformer_only": ("tmpc step, transformer only", "#ff7f0e"),
}
#: Panels: (protocol, segment, title), drawn left to right when present.
PANELS = (
    ("closed_loop", "all", "closed-loop test episodes"),
    ("iid", "all", "i.i.d. test split"),
    ("closed_loop_switch", "switch", "first step after a reference switch"),
)


def _panel(axis: Any, rows: pd.DataFrame, robots: list[str]) -> None:
    """Median bars with whiskers to p99 per robot × method."""
    methods = [m for m in METHODS if m in set(rows["method"])]
    width = 0.84 / max(len(methods), 1)
    table = rows.set_index(["robot", "method"])
    centres = np.arange(len(robots), dtype=float)
    for k, method in enumerate(methods):
        label, colour = METHODS[method]
        keys = [(robot, method) for robot in robots if (robot, method) in table.index]
        if not keys:
            continue
        x = np.array([robots.index(robot) for robot, _ in keys]) - 0.42 + width * (k + 0.5)
        median = table.loc[keys, "median_us"].to_numpy(dtype=float)
        p99 = table.loc[keys, "p99_us"].to_numpy(dtype=float)
        certified = table.loc[keys, "certified"].to_numpy(dtype=float)
        hatch = "////" if np.any(certified < 1.0) else None
        axis.bar(x, median, width * 0.9, color=colour, hatch=hatch, edgecolor="k",
                 linewidth=0.4, label=label)  # fmt: skip
        axis.errorbar(x, median, yerr=[np.zeros_like(median), p99 - median], fmt="none",
                      ecolor="k", elinewidth=0.8, capsize=2.0)  # fmt: skip
    names = [ROBOT_LABELS.get(robot, robot).replace(" (", "\n(") for robot in robots]
    axis.set_xticks(centres, names)
    axis.set_yscale("log")
    axis.set_ylabel("wall time per step [µs] (log)")
    axis.grid(True, axis="y", which="both", alpha=0.3)


def step_figure(step: pd.DataFrame) -> Any:
    """The figure of the module docstring from ``step.csv``."""
    plt = pyplot()
    panels = [
        (protocol, segment, title)
        for protocol, segment, title in PANELS
        if ((step["protocol"] == protocol) & (step["segment"] == segment)).any()
    ]
    figure, axes = plt.subplots(
        1, len(panels), figsize=(4.6 * len(panels) + 1.0, 3.8), squeeze=False, sharey=True
    )
    widest = axes[0, 0], 0
    for axis, (protocol, segment, title) in zip(axes[0], panels, strict=True):
        rows = step[(step["protocol"] == protocol) & (step["segment"] == segment)]
        _panel(axis, rows, ordered(rows["robot"], ROBOTS))
        steps = int(rows["calls"].max())
        axis.set_title(f"{title}\n(up to {steps} timed steps per bar)", fontsize=9)
        if rows["method"].nunique() > widest[1]:
            widest = axis, rows["method"].nunique()
    figure.suptitle("One MPC step, batch 1, one thread: median (bar) and 99th percentile (whisker)")
    figure.tight_layout()
    handles, labels = widest[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4,
                  fontsize=8, frameon=False)  # fmt: skip
    return figure


def plan(tables: Tables) -> list[Planned]:
    """The step figure when ``step.csv`` exists and has a panel's rows."""
    step = tables("step.csv")
    if step is None or not any(
        ((step["protocol"] == p) & (step["segment"] == s)).any() for p, s, _ in PANELS
    ):
        note = f"skipped the step figure: {tables.missing('step.csv')}"
        return [Planned(stem("step"), note=note)]
    return [Planned(stem("step"), partial(step_figure, step))]
