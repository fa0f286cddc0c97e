"""The closed-loop figure per robot: full MPC vs TransformerMPC from the same initial states.

Read from ``closed_loop.csv`` and, for the physical names, units and bounds
of its ``state_<j>`` / ``input_<j>`` columns, ``closed_loop_signals.csv``
(both written by ``tmpc bench closedloop``; without the second the columns
keep their CSV names).

* **Left column**: the states that move most in the first episode (up to
  four, one axis each, in their units), full MPC solid and TransformerMPC
  dashed on top. Every TransformerMPC answer is certified optimal for the
  original QP, so the lines coincide (the largest gap over all episodes and
  states is in the title).
* **Middle column**: the inputs applied in the first episode (up to four: those
  nearest their bounds), with the MPC's bounds dotted.
* **Right, top**: rows of the QP active at the optimum per step (every
  episode), rows TransformerMPC's answering QP kept, and the QP's row count.
* **Right, bottom**: the controller's wall time per step of both, every
  episode, on a log axis; steps where TransformerMPC did not answer from its
  first reduced QP (repair or full fallback) are crossed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.catalog import Planned, Tables, stem
from tmpc.outputs.figures.style import COLOURS, legend_outside, pyplot
from tmpc.outputs.schemas import ROBOT_LABELS, ROBOTS, ordered

__all__ = ["Channel", "channels", "closed_loop_figure", "moving_states", "plan"]

#: Line style, width, opacity and legend name of each controller's traces.
_STYLES: dict[str, tuple[Any, float, float, str]] = {
    "full": ("-", 2.4, 0.5, "full MPC"),
    "tmpc": ("--", 1.2, 1.0, "TransformerMPC"),
}


@dataclass(frozen=True)
class Channel:
    """How one ``state_<j>`` / ``input_<j>`` column is shown.

    Attributes
    ----------
    name:
        Physical name (the CSV column when unknown).
    unit:
        Unit (``"-"``: dimensionless; empty when unknown).
    lower, upper:
        The MPC's bounds in ``unit`` (infinite when none).
    """

    name: str
    unit: str
    lower: float = -np.inf
    upper: float = np.inf

    @property
    def label(self) -> str:
        """``"pitch [rad]"``."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name


def channels(signals: pd.DataFrame | None, robot: str) -> dict[str, Channel]:
    """Column → :class:`Channel` of ``robot`` from ``closed_loop_signals.csv`` (empty if none)."""
    if signals is None:
        return {}
    rows = signals[signals["robot"].astype(str) == robot]
    return {
        str(r.column): Channel(str(r.name), str(r.unit), float(r.lower), float(r.upper))
        for r in rows.itertuples(index=False)
    }


def moving_states(block: pd.DataFrame, count: int = 4, prefix: str = "state_") -> list[str]:
    """The ``count`` ``<prefix><j>`` columns with the largest range (finite values only), in
    index order."""
    columns = [c for c in block.columns if c.startswith(prefix) and block[c].notna().any()]
    ranges = {c: float(np.nanmax(block[c]) - np.nanmin(block[c])) for c in columns}
    chosen = sorted(columns, key=lambda c: -ranges[c])[:count]
    return sorted(chosen, key=lambda c: int(c[len(prefix) :]))


def _nearest_bounds(block: pd.DataFrame, known: dict[str, Channel], count: int = 4) -> list[str]:
    """The ``count`` input columns that come nearest their bounds (largest range if none)."""
    columns = moving_states(block, count=10_000, prefix="input_")

    def closeness(column: str) -> tuple[bool, float]:
        """(bounded, how near its bounds it comes: 1 = on one) or (False, its range)."""
        channel = known.get(column)
        values = block[column].to_numpy(dtype=float)
        if channel is None or not np.isfinite([channel.lower, channel.upper]).all():
            return False, float(np.nanmax(values) - np.nanmin(values))
        half = 0.5 * (channel.upper - channel.lower)
        return True, float(np.nanmax(np.abs(values - channel.lower - half)) / half)

    chosen = sorted(columns, key=closeness, reverse=True)[:count]
    return sorted(chosen, key=lambda c: int(c.split("_")[1]))


def _max_gap(block: pd.DataFrame) -> float:
    from tmpc.experiments.closed_loop import trajectory_gaps

    gaps = trajectory_gaps(block)
    return float(gaps["max_state_gap"].max()) if len(gaps) else float("nan")


def _shown_bounds(values: np.ndarray, channel: Channel, column: str) -> list[float]:
    """The channel's finite bounds; for a state only when it comes within half of its box
    (a far bound would flatten the trajectory)."""
    bounds = [b for b in (channel.lower, channel.upper) if np.isfinite(b)]
    if column.startswith("input_") or len(bounds) < 2:
        return bounds
    half = 0.5 * (channel.upper - channel.lower)
    reach = np.nanmax(np.abs(values - channel.lower - half)) / half
    return bounds if reach >= 0.5 else []


def _trace(axis: Any, first: pd.DataFrame, column: str, channel: Channel, colour: Any) -> None:
    """One column of episode 0, both controllers; the channel's finite bounds dotted."""
    for controller, (style, width, alpha, label) in _STYLES.items():
        rows = first[first["controller"] == controller].sort_values("step")
        axis.plot(rows["time"], rows[column], style, color=colour, linewidth=width, alpha=alpha,
                  label=label)  # fmt: skip
    for bound in _shown_bounds(first[column].to_numpy(dtype=float), channel, column):
        axis.axhline(bound, color=COLOURS["paper"], linestyle=":", linewidth=1.2,
                     label="MPC bound")  # fmt: skip
    axis.set_ylabel(channel.label, fontsize=7.5)
    axis.tick_params(labelsize=7)
    axis.grid(True, alpha=0.3)


def _column_of_traces(
    figure: Any, grid: Any, col: int, first: pd.DataFrame, columns: list[str], known: dict
) -> list[Any]:
    """Up to four stacked axes of ``columns`` in grid column ``col`` (sharing the time axis)."""
    colours = pyplot().get_cmap("tab10")
    axes: list[Any] = []
    for k, column in enumerate(columns):
        axis = figure.add_subplot(grid[k, col], sharex=axes[0] if axes else None)
        default = Channel(column, "simulator units" if column.startswith("state_") else "")
        _trace(axis, first, column, known.get(column, default), colours(k + 4 * col))
        axes.append(axis)
    if axes:
        axes[-1].set_xlabel("time [s]", fontsize=8)
    return axes


def _active_rows(axis: Any, block: pd.DataFrame) -> None:
    """Active rows at the optimum per step, rows TransformerMPC kept, and all rows."""
    if "active_rows" not in block.columns:
        axis.set_axis_off()
        axis.text(0.5, 0.5, "no active-row counts in closed_loop.csv:\nrerun tmpc bench closedloop",
                  ha="center", va="center", transform=axis.transAxes, fontsize=8)  # fmt: skip
        return
    full, tmpc = (block[block["controller"] == c] for c in ("full", "tmpc"))
    for k, (_, rows) in enumerate(full.groupby("episode")):
        axis.plot(rows["step"], rows["active_rows"], "-", color="k", linewidth=1.0,
                  alpha=0.7, label="active at the optimum" if k == 0 else None)  # fmt: skip
    for k, (_, rows) in enumerate(tmpc.groupby("episode")):
        axis.plot(rows["step"], rows["rows_kept"], "--", color=COLOURS["tmpc"], linewidth=1.0,
                  label="kept by TransformerMPC" if k == 0 else None)  # fmt: skip
    axis.axhline(float(block["rows"].max()), color=COLOURS["full"], linestyle=":",
                 label="all rows of the QP")  # fmt: skip
    axis.set_yscale("symlog", linthresh=1.0)
    axis.set_ylim(0.0, 3.0 * float(block["rows"].max()))
    axis.set(xlabel="MPC step", ylabel="constraint rows")
    axis.set_title("rows per step, all episodes", fontsize=9)
    axis.grid(True, which="both", alpha=0.3)
    legend_outside(axis, fontsize=7)


def _step_times(axis: Any, block: pd.DataFrame) -> None:
    """Per-step controller time of both controllers; repair/full steps crossed."""
    for controller in ("full", "tmpc"):
        rows = block[block["controller"] == controller]
        axis.plot(rows["step"], 1e3 * rows["solve_time"], ".", markersize=3,
                  color=COLOURS[controller], label=_STYLES[controller][3])  # fmt: skip
    if "path" in block.columns:
        missed = block[(block["controller"] == "tmpc") & (block["path"] != "reduced")]
        if len(missed):
            axis.plot(missed["step"], 1e3 * missed["solve_time"], "x", color="k",
                      label="TransformerMPC: repair / full fallback")  # fmt: skip
    axis.set(xlabel="MPC step", ylabel="controller time per step [ms] (log)", yscale="log")
    axis.set_title("per-step solve time, all episodes", fontsize=9)
    axis.grid(True, which="both", alpha=0.3)
    legend_outside(axis, fontsize=7)


def _trace_legend(figure: Any) -> None:
    """The line styles of the state and input panels, below them."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="0.3", linestyle=style, linewidth=width, alpha=alpha, label=label)
        for style, width, alpha, label in _STYLES.values()
    ]
    handles.append(Line2D([], [], color=COLOURS["paper"], linestyle=":", label="MPC bound"))
    figure.legend(handles=handles, loc="lower center", ncols=len(handles), fontsize=8,
                  frameon=False, bbox_to_anchor=(0.36, 0.0))  # fmt: skip


def closed_loop_figure(frame: pd.DataFrame, robot: str, signals: pd.DataFrame | None = None) -> Any:
    """The figure of the module docstring for ``robot`` from ``closed_loop.csv`` (and
    ``closed_loop_signals.csv``, optional)."""
    plt = pyplot()
    block = frame[frame["robot"] == robot].dropna(axis=1, how="all")
    first = block[block["episode"] == block["episode"].min()]
    known = channels(signals, robot)
    reference = first[first["controller"] == "full"]
    figure = plt.figure(figsize=(16, 8.5))
    grid = figure.add_gridspec(4, 3, width_ratios=(1, 1, 1.05), wspace=0.32, hspace=0.35)
    states = _column_of_traces(figure, grid, 0, first, moving_states(reference), known)
    inputs = _column_of_traces(figure, grid, 1, first, _nearest_bounds(reference, known), known)
    if states:
        states[0].set_title("states, episode 0: full MPC (solid), TransformerMPC (dashed)",
                            fontsize=9)  # fmt: skip
    if inputs:
        inputs[0].set_title("inputs applied, episode 0, with the MPC's bounds", fontsize=9)
        _trace_legend(figure)
    right = grid[:, 2].subgridspec(2, 1, hspace=0.4)
    _active_rows(figure.add_subplot(right[0]), block)
    _step_times(figure.add_subplot(right[1]), block)
    figure.suptitle(
        f"{ROBOT_LABELS.get(robot, robot)} in closed loop ({block['episode'].nunique()} "
        f"episodes): largest state gap between the controllers {_max_gap(block):.1e}"
    )
    return figure


def plan(tables: Tables) -> list[Planned]:
    """One closed-loop figure per robot of ``closed_loop.csv``."""
    closed = tables("closed_loop.csv")
    if closed is None:
        note = f"skipped the closed-loop figures: {tables.missing('closed_loop.csv')}"
        return [Planned("closed_loop", note=note)]
    signals = tables("closed_loop_signals.csv")
    return [
        Planned(stem("closed_loop", r), partial(closed_loop_figure, closed, r, signals))
        for r in ordered(closed["robot"], ROBOTS)
    ]
