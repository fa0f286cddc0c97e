"""Latency distribution: median (p50) and 99th percentile (p99) per method, solver and robot.

From the per-instance end-to-end times of ``sweep.csv`` (``time``: what a
controller pays per QP, build and verification included) on the headline
protocol (``closed_loop`` rows; a sweep without a ``protocol`` column counts
as ``iid``). One panel per robot; per solver one bar per method (height: p50)
with a whisker up to p99, on a log axis in µs or ms. A real-time controller
needs the p99 below its sampling period: a mean can hide rare slow steps
(repairs, full fallbacks).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.catalog import Planned, Tables, protocol_label, stem
from tmpc.outputs.figures.style import COLOURS, legend_outside, pyplot
from tmpc.outputs.schemas import ROBOT_LABELS, ROBOTS, SOLVERS, headline, ordered

__all__ = ["METHODS", "latency_figure", "percentiles", "plan"]

#: The methods shown (``sweep.csv`` ``method``) and their legend names.
METHODS: dict[str, str] = {
    "full": "full MPC (build + solve)",
    "tmpc": "TransformerMPC end to end",
    "kkt": "TransformerMPC, analytic (kkt)",
    "kkt_hot": "TransformerMPC, analytic + hot fallback",
}


def percentiles(sweep: pd.DataFrame) -> pd.DataFrame:
    """p50 and p99 (s) of ``time`` per robot, solver and method of :data:`METHODS` (headline
    protocol), with the instance count ``n``."""
    rows, _ = headline(sweep)
    rows = rows[rows["method"].isin(list(METHODS))]
    grouped = rows.groupby(["robot", "solver", "method"])["time"]
    table = grouped.quantile([0.5, 0.99]).unstack()
    table.columns = ["p50", "p99"]
    return table.assign(n=grouped.size()).reset_index()


def _unit(values: np.ndarray) -> tuple[str, float]:
    """``("µs", 1e6)`` when the typical value is below 1 ms, else ``("ms", 1e3)``."""
    finite = values[np.isfinite(values)]
    return ("µs", 1e6) if len(finite) and np.median(finite) < 1e-3 else ("ms", 1e3)


def _panel(axis: Any, block: pd.DataFrame, unit: tuple[str, float]) -> None:
    """Bars (p50) and whiskers (to p99) per solver × method of one robot."""
    from matplotlib.ticker import FuncFormatter

    solvers = ordered(block["solver"], SOLVERS)
    methods = [m for m in METHODS if m in set(block["method"])]
    width = 0.8 / max(len(methods), 1)
    table = block.set_index(["solver", "method"])
    for k, method in enumerate(methods):
        x = np.arange(len(solvers), dtype=float) - 0.4 + width * (k + 0.5)
        keys = [(s, method) for s in solvers]
        p50 = np.array([table["p50"].get(key, np.nan) for key in keys], dtype=float) * unit[1]
        p99 = np.array([table["p99"].get(key, np.nan) for key in keys], dtype=float) * unit[1]
        shown = np.isfinite(p50)
        axis.bar(x[shown], p50[shown], width * 0.9, color=COLOURS[method], label=METHODS[method])
        axis.vlines(x[shown], p50[shown], p99[shown], colors="k", linewidth=1.0)
        axis.plot(x[shown], p99[shown], "_", color="k", markersize=7, markeredgewidth=1.4,
                  label="p99 (top of the whisker)" if k == 0 else None)  # fmt: skip
    axis.set_xticks(np.arange(len(solvers), dtype=float), solvers)
    axis.set_yscale("log")
    axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_ylabel(f"time per QP [{unit[0]}] (log)")
    axis.grid(True, axis="y", which="both", alpha=0.3)


def latency_figure(sweep: pd.DataFrame) -> Any:
    """The figure of the module docstring from ``sweep.csv``."""
    plt = pyplot()
    protocol = headline(sweep)[1]
    table = percentiles(sweep)
    robots = ordered(table["robot"], ROBOTS)
    unit = _unit(table["p50"].to_numpy(dtype=float))
    figure, axes = plt.subplots(len(robots), 1, figsize=(12, 3.2 * len(robots)), squeeze=False)
    for axis, robot in zip(axes[:, 0], robots, strict=True):
        block = table[table["robot"] == robot]
        _panel(axis, block, unit)
        n = int(block["n"].max())
        axis.set_title(f"{ROBOT_LABELS.get(robot, robot)}: {n} test problems per bar", fontsize=9)
    legend_outside(axes[0, 0])
    figure.suptitle(
        f"Latency per QP, {protocol_label(protocol)}: median (bar) and 99th percentile (whisker)"
    )
    figure.tight_layout()
    return figure


def plan(tables: Tables) -> list[Planned]:
    """The latency figure when ``sweep.csv`` has any method of :data:`METHODS`."""
    sweep = tables("sweep.csv")
    if sweep is None or not sweep["method"].isin(list(METHODS)).any():
        note = f"skipped the latency figure: {tables.missing('sweep.csv')}"
        return [Planned(stem("latency"), note=note)]
    return [Planned(stem("latency"), partial(latency_figure, sweep))]
