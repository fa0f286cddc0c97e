"""The rows of ``results/step.csv`` from the timed calls of ``tmpc bench step``.

:func:`summarise` turns one stream's calls (one row per timed call, with the step's
segment label and flags) into one row per segment × method; :func:`format_step_table`
prints the ``all`` rows. The columns are documented in :mod:`tmpc.experiments.step_bench`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

__all__ = ["CANDIDATES", "COLUMNS", "FLAG_SEGMENTS", "format_step_table", "summarise"]

#: Candidates of :class:`tmpc.control.step.StepController`, in the order it tries them
#: (``share_<candidate>`` columns; an ``error`` share counts steps that raised).
CANDIDATES = ("previous", "predicted", "active_set", "fallback")
#: Columns of ``step.csv`` before the ``share_<candidate>`` columns.
COLUMNS = (
    "robot", "protocol", "segment", "method", "n", "calls", "median_us", "p99_us", "mean_us",
    "certified", "max_dz", "median_iterations", "max_iterations",
)  # fmt: skip
#: Segments of ``step.csv`` besides the streams' own labels, from per-step flags.
FLAG_SEGMENTS = ("hard", "start")


def summarise(calls: pd.DataFrame, robot: str, protocol: str) -> pd.DataFrame:
    """``step.csv`` rows of one stream: per segment and method, over every timed call."""
    rows = []
    masks = {"all": np.ones(len(calls), dtype=bool)}
    masks |= {label: (calls["segment"] == label).to_numpy() for label in _labels(calls)}
    for flag in FLAG_SEGMENTS:
        if flag in calls.columns and calls[flag].any():
            masks[flag] = calls[flag].to_numpy(dtype=bool)
    for segment, mask in masks.items():
        part = calls[mask]
        for method, frame in part.groupby("method", sort=False):
            us = frame["us"].to_numpy()
            row: dict[str, Any] = {
                "robot": robot, "protocol": protocol, "segment": segment, "method": method,
                "n": int(frame["instance"].nunique()), "calls": len(frame),
                "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                "mean_us": float(us.mean()), "certified": float(frame["certified"].mean()),
                "max_dz": float(frame["dz"].max()),
                "median_iterations": _median_known(frame["iterations"]),
                "max_iterations": _max_known(frame["iterations"]),
            }  # fmt: skip
            if str(method).startswith("tmpc"):
                shares = frame["candidate"].value_counts(normalize=True)
                names = [*CANDIDATES, *sorted(set(shares.index) - set(CANDIDATES))]
                row.update({f"share_{name}": float(shares.get(name, 0.0)) for name in names})
            rows.append(row)
    return pd.DataFrame(rows)


def _labels(calls: pd.DataFrame) -> list[str]:
    """The streams' own segment labels other than ``all`` (``switch``, ``track``)."""
    return sorted(set(calls["segment"]) - {"all"})


def _max_known(iterations: pd.Series) -> float:
    """The largest known iteration count; NaN when none is known."""
    known = iterations[iterations >= 0]
    return float(known.max()) if len(known) else float("nan")


def _median_known(iterations: pd.Series) -> float:
    """The median of the known iteration counts (``-1``: unknown); NaN when none is known."""
    known = iterations[iterations >= 0]
    return float(known.median()) if len(known) else float("nan")


def format_step_table(table: pd.DataFrame) -> str:
    """The ``all`` rows as text: median / p99 µs, certified fraction and max dz per method."""
    rows = table[table["segment"] == "all"]
    lines = [f"{'robot':>10} {'protocol':>18} {'method':>27} {'median':>9} {'p99':>9} cert  max_dz"]
    for _, r in rows.iterrows():
        lines.append(
            f"{r['robot']:>10} {r['protocol']:>18} {r['method']:>27} {r['median_us']:9.1f} "
            f"{r['p99_us']:9.1f} {r['certified']:4.2f}  {r['max_dz']:.1e}"
        )
    return "\n".join(lines)
