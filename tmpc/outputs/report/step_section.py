"""Report section 1, continued: the sections that appear only when their CSV exists.

* the paper's accounting on the sparse and the condensed form
  (``results/accounting.csv``), written by ``accounting_section(results) -> str``
  of the first module of :data:`ACCOUNTING_MODULES` that exists, imported
  lazily: a results folder with the CSV but a tmpc without such a module gets
  a note instead;
* the step benchmark (``results/step.csv``: one row per robot, protocol and
  method with ``n``, ``median_us``, ``p99_us``, ``certified``, ``max_dz``):
  a table and, per robot and protocol, a sentence comparing ``tmpc_step``
  with ``daqp_lean_hot``.
"""

from __future__ import annotations

import importlib

import numpy as np
import pandas as pd

from tmpc.outputs.report.context import ReportContext, number, table, times
from tmpc.outputs.schemas import ROBOTS, ordered, with_protocol

__all__ = ["ACCOUNTING_MODULES", "STEP_COLUMNS", "STEP_PAIR", "accounting_lines", "step_section"]

#: Modules that may provide ``accounting_section(results: Path) -> str``, tried in order
#: (module file names are unique across tmpc, and ``tmpc.experiments.accounting`` exists).
ACCOUNTING_MODULES = ("tmpc.outputs.report.ceiling", "tmpc.outputs.report.accounting")
#: The two methods the step section compares: (ours, the reference).
STEP_PAIR = ("tmpc_step", "daqp_lean_hot")
#: Columns of ``step.csv`` the table shows, with their headings.
STEP_COLUMNS = {
    "protocol": "protocol", "robot": "robot", "segment": "steps of", "method": "method",
    "n": "steps", "median_us": "median [µs]", "p99_us": "p99 [µs]",
    "median_iterations": "median iterations", "certified": "certified", "max_dz": "max Δz",
}  # fmt: skip
#: Segments of ``step.csv`` the report compares apart, with what they are.
STEP_SEGMENTS = {
    "hard": "the steps whose optimal active set is not the previous step's shifted by one "
    "stage (episode starts included)",
    "start": "the first step of each episode",
    "switch": "the first step after a reference switch",
}


def accounting_lines(ctx: ReportContext) -> list[str]:
    """The sparse-vs-condensed accounting tables when ``accounting.csv`` exists, else nothing."""
    if not ctx.inputs.path("accounting.csv").exists():
        return []
    for name in ACCOUNTING_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        if hasattr(module, "accounting_section"):
            text = str(module.accounting_section(ctx.inputs.results))
            return [*text.rstrip("\n").splitlines(), ""]
    return [
        "*`accounting.csv` exists, but this tmpc has no module to render it "
        f"({', '.join(f'`{n}`' for n in ACCOUNTING_MODULES)}): update tmpc and rerun "
        "`tmpc report`.*",
        "",
    ]


def _cell(column: str, value: object) -> str:
    if column == "max_dz":
        return number(value)
    if isinstance(value, float | np.floating):
        return f"{float(value):.4g}"
    return str(value)


def step_speedups(block: pd.DataFrame, segment: str = "all") -> tuple[float, float] | None:
    """``daqp_lean_hot`` ÷ ``tmpc_step`` of one robot and protocol: (median, p99), over the
    stream's steps in ``segment``; ``None`` when either method is missing."""
    if "segment" in block.columns:
        block = block[block["segment"] == segment]
    ours, reference = (block[block["method"] == m] for m in STEP_PAIR)
    if ours.empty or reference.empty:
        return None
    a, b = ours.iloc[0], reference.iloc[0]
    tail = float(b["p99_us"]) / float(a["p99_us"]) if "p99_us" in block else float("nan")
    return float(b["median_us"]) / float(a["median_us"]), tail


def _comparison(ctx: ReportContext, frame: pd.DataFrame, protocols: list[str]) -> list[str]:
    """The generated sentence: the speedup of ``tmpc_step`` over ``daqp_lean_hot`` per robot
    and protocol, and how often it is faster."""
    cells, faster = [], 0
    for protocol in protocols:
        block = frame[frame["protocol"] == protocol]
        for robot in ordered(block["robot"], ROBOTS):
            pair = step_speedups(block[block["robot"] == robot])
            if pair is not None:
                cells.append(f"{robot} {ctx.name(protocol)} {times(pair[0])} / {times(pair[1])}")
                faster += pair[0] > 1
    if not cells:
        return []
    ours, reference = STEP_PAIR
    return [
        f"Speedup of `{ours}` over `{reference}` (the reference's time ÷ ours, at the median / "
        f"at the p99; below 1×: slower): {'; '.join(cells)}. `{ours}` has the lower median in "
        f"{faster} of {len(cells)} robot × protocol pairs.",
        "",
        *_segment_comparison(ctx, frame, protocols),
    ]


def _segment_comparison(ctx: ReportContext, frame: pd.DataFrame, protocols: list[str]) -> list[str]:
    """One sentence per segment of :data:`STEP_SEGMENTS` present: the median speedup of
    ``tmpc_step`` over ``daqp_lean_hot`` on the same steps, per robot and protocol."""
    if "segment" not in frame.columns:
        return []
    lines = []
    for segment, meaning in STEP_SEGMENTS.items():
        cells, faster = [], 0
        for protocol in protocols:
            block = frame[frame["protocol"] == protocol]
            for robot in ordered(block["robot"], ROBOTS):
                pair = step_speedups(block[block["robot"] == robot], segment)
                if pair is not None:
                    cells.append(f"{robot} {ctx.name(protocol)} {times(pair[0])}")
                    faster += pair[0] >= 1
        if cells:
            lines += [
                f"On {meaning} (segment `{segment}`), at the median: {'; '.join(cells)} "
                f"(at least as fast in {faster} of {len(cells)}).",
                "",
            ]
    return lines


def step_section(ctx: ReportContext) -> list[str]:
    """The step benchmark when ``step.csv`` exists, else nothing."""
    frame = ctx.csv("step.csv")
    if frame is None:
        return []
    frame = with_protocol(frame)
    protocols = ordered(frame["protocol"], dict.fromkeys((ctx.headline, "closed_loop", "iid")))
    order = {name: i for i, name in enumerate((*protocols, *ROBOTS))}
    frame = frame.sort_values(
        ["protocol", "robot"], key=lambda c: c.map(order).fillna(99), kind="stable"
    )
    shown = [c for c in STEP_COLUMNS if c in frame.columns]
    rows = [
        [ctx.name(row[c]) if c == "protocol" else _cell(c, row[c]) for c in shown]
        for _, row in frame.iterrows()
    ]
    return [
        "### One MPC step, end to end (`step.csv`)",
        "",
        *ctx.figure_of("step", "one MPC step per method"),
        "Wall time of one whole controller step per method (microseconds: the median and the "
        "99th percentile over the steps; certified: the step's answer passed the KKT check; "
        "max Δz: the largest distance to the dataset's optimum):",
        "",
        *table([STEP_COLUMNS[c] for c in shown], rows, "lll"),
        *_comparison(ctx, frame, protocols),
    ]
