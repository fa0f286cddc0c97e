"""The closed-loop figure per robot: full MPC vs TransformerMPC from the same initial states.

Left: the states that move most in the first episode (up to four), full MPC
solid and TransformerMPC dashed on top; since every TransformerMPC answer is
certified optimal for the original QP the lines coincide (the largest gap
over all episodes and states is in the title). Right: the controller's
wall time per step of both, every episode, on a log axis; steps where
TransformerMPC did not answer from its first reduced QP (repair or full
fallback) are crossed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.style import COLOURS, pyplot
from tmpc.outputs.schemas import ROBOT_LABELS

__all__ = ["closed_loop_figure", "moving_states"]


def moving_states(block: pd.DataFrame, count: int = 4) -> list[str]:
    """The ``count`` state columns with the largest range (finite values only), in index order."""
    columns = [c for c in block.columns if c.startswith("state_") and block[c].notna().any()]
    ranges = {c: float(np.nanmax(block[c]) - np.nanmin(block[c])) for c in columns}
    chosen = sorted(columns, key=lambda c: -ranges[c])[:count]
    return sorted(chosen, key=lambda c: int(c.split("_")[1]))


def _max_gap(block: pd.DataFrame) -> float:
    from tmpc.experiments.closed_loop import trajectory_gaps

    gaps = trajectory_gaps(block)
    return float(gaps["max_state_gap"].max()) if len(gaps) else float("nan")


def closed_loop_figure(frame: pd.DataFrame, robot: str) -> Any:
    """The figure of the module docstring for ``robot`` from ``closed_loop.csv``."""
    plt = pyplot()
    block = frame[frame["robot"] == robot].dropna(axis=1, how="all")
    first = block[block["episode"] == block["episode"].min()]
    states = moving_states(first[first["controller"] == "full"])
    colours = plt.get_cmap("tab10")
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for k, state in enumerate(states):
        for controller, style in (("full", "-"), ("tmpc", "--")):
            rows = first[first["controller"] == controller].sort_values("step")
            left.plot(
                rows["time"],
                rows[state],
                style,
                color=colours(k),
                linewidth=2.2 if controller == "full" else 1.1,
                alpha=0.55 if controller == "full" else 1.0,
                label=f"{state} ({controller})",
            )
    left.set(xlabel="time [s]", ylabel="state (simulator units)")
    left.set_title("trajectory, episode 0: full (solid) vs TransformerMPC (dashed)", fontsize=9)
    left.legend(fontsize=6, ncols=2)
    left.grid(True, alpha=0.3)
    for controller in ("full", "tmpc"):
        rows = block[block["controller"] == controller]
        right.plot(
            rows["step"],
            1e3 * rows["solve_time"],
            ".",
            markersize=3,
            color=COLOURS[controller],
            label="full MPC" if controller == "full" else "TransformerMPC",
        )
    if "path" in block.columns:
        missed = block[(block["controller"] == "tmpc") & (block["path"] != "reduced")]
        if len(missed):
            right.plot(
                missed["step"],
                1e3 * missed["solve_time"],
                "x",
                color="k",
                label="repair / full fallback",
            )
    right.set(xlabel="MPC step", ylabel="controller time per step [ms] (log)", yscale="log")
    right.set_title("per-step solve time, all episodes", fontsize=9)
    right.legend(fontsize=7)
    right.grid(True, which="both", alpha=0.3)
    episodes = block["episode"].nunique()
    figure.suptitle(
        f"{ROBOT_LABELS.get(robot, robot)} in closed loop ({episodes} episodes): "
        f"largest state gap {_max_gap(block):.1e}"
    )
    figure.tight_layout()
    return figure
