"""Report section 1, continued: the fastest solver, where the time goes, inference latency.

Per protocol (headline first) from ``speedups.csv`` and ``sweep.csv``; the
inference latency of the headline models from ``inference.csv``. The
per-solver reasons are in :mod:`tmpc.outputs.report.solver_families`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures.solve_times import STAGES
from tmpc.outputs.report.context import ReportContext, ms, pct, table, times
from tmpc.outputs.schemas import ROBOTS, SOLVERS, ordered

__all__ = ["breakdown_section", "fastest", "fastest_section", "inference_section"]


def _best(block: pd.DataFrame, column: str) -> tuple[str, float]:
    if column not in block or block[column].isna().all():
        return "–", float("nan")
    row = block.loc[block[column].idxmin()]
    return str(row["solver"]), float(row[column])


def fastest(speedups: pd.DataFrame) -> dict[str, dict[str, tuple[str, float]]]:
    """Per robot, the backend and mean time (s) of the fastest cell of each method.

    Keys of the inner mapping: ``full``, ``full_hot``, ``tmpc``, ``oracle``, ``kkt``,
    ``kkt_hot``.
    """
    best = {}
    for robot in ordered(speedups["robot"], ROBOTS):
        block = speedups[speedups["robot"] == robot]
        best[robot] = {
            method: _best(block, f"mean_{method}")
            for method in ("full", "full_hot", "tmpc", "oracle", "kkt", "kkt_hot")
        }
    return best


def fastest_section(ctx: ReportContext) -> list[str]:
    """Why not just use the fastest solver: best tmpc end to end vs the fastest plain full."""
    lines = ["### Why not just use the fastest solver?", ""]
    if ctx.csv("speedups.csv") is None:
        return lines + ctx.missing("speedups.csv", "tmpc bench sweep")
    rows = []
    for protocol in ctx.protocols("speedups.csv"):
        speedups = ctx.frame("speedups.csv", protocol)
        for robot, best in (fastest(speedups) if speedups is not None else {}).items():
            rows.append([ctx.name(protocol), robot, *_fastest_cells(best)])
    return [
        *lines,
        "A practitioner would first switch to the fastest solver, and run it the way its "
        "authors recommend inside an MPC loop. Per protocol and robot, the fastest plain full "
        "solve (end to end: build + solve), cold and with the backend's persistent workspace "
        "(`full_hot`), against TransformerMPC end to end with its best backend (mean times in "
        "ms; × is the ratio of mean times over the fastest cold full, and over the fastest "
        "hot full where marked; `kkt_hot` is the analytic path falling back to the full QP in "
        "the persistent workspace, started from the predicted working set):",
        "",
        *table(
            ["protocol", "robot", "fastest full [ms]", "fastest full_hot [ms]", "best tmpc [ms]",
             "× cold", "× hot", "best oracle [ms]", "× cold", "best kkt [ms]", "× cold", "× hot",
             "best kkt_hot [ms]", "× cold", "× hot"],
            rows,
            "lll",
        ),
    ]  # fmt: skip


def _fastest_cells(best: dict[str, tuple[str, float]]) -> list[str]:
    (full_solver, full), (hot_solver, hot) = best["full"], best["full_hot"]
    (tmpc_solver, tmpc), (oracle_solver, oracle) = best["tmpc"], best["oracle"]
    (kkt_solver, kkt), (kkt_hot_solver, kkt_hot) = best["kkt"], best["kkt_hot"]
    return [
        f"{full_solver} {ms(full)}", f"{hot_solver} {ms(hot)}", f"{tmpc_solver} {ms(tmpc)}",
        times(full / tmpc), times(hot / tmpc), f"{oracle_solver} {ms(oracle)}",
        times(full / oracle), f"{kkt_solver} {ms(kkt)}", times(full / kkt), times(hot / kkt),
        f"{kkt_hot_solver} {ms(kkt_hot)}", times(full / kkt_hot), times(hot / kkt_hot),
    ]  # fmt: skip


def _path_shares(block: pd.DataFrame) -> str:
    shares = block["path"].value_counts(normalize=True)
    return ", ".join(f"{path} {pct(share)}" for path, share in shares.items())


def breakdown_section(ctx: ReportContext) -> list[str]:
    """Mean stage times of TransformerMPC per protocol × robot × solver, and how answers
    were obtained."""
    lines = ["### Where TransformerMPC's time goes", ""]
    sweep = ctx.csv("sweep.csv")
    if sweep is None:
        return lines + ctx.missing("sweep.csv", "tmpc bench sweep")
    tmpc = sweep[sweep["method"] == "tmpc"]
    stages = [s for s in STAGES if s in tmpc.columns]
    order = {name: i for i, name in enumerate((*ctx.protocols("sweep.csv"), *ROBOTS, *SOLVERS))}
    rows: list[list[Any]] = []
    keys = ["protocol", "robot", "solver"]
    for (protocol, robot, solver), block in tmpc.groupby(keys, sort=False):
        means = block[stages].mean()
        rows.append([protocol, robot, solver, *(ms(means[s]) for s in stages), _path_shares(block)])
    rows.sort(key=lambda r: tuple(order.get(r[i], 99) for i in range(3)))
    rows = [[ctx.name(row[0]), *row[1:]] for row in rows]
    return [
        *lines,
        *ctx.figure_of("breakdown", "time per stage of TransformerMPC"),
        "Mean ms per QP of each stage (`sweep.csv`, method `tmpc`), and how the answers were "
        "obtained (reduced: first reduced QP accepted; repaired: after adding violated rows; "
        "full: fallback):",
        "",
        *table(
            ["protocol", "robot", "solver", *(f"{STAGES[s]} [ms, mean]" for s in stages),
             "answers"],
            rows,
            "lll",
        ),
    ]  # fmt: skip


def inference_section(ctx: ReportContext) -> list[str]:
    """The predictor's latency (``inference.csv``) and what the sweep measured in the loop."""
    lines = ["### Inference latency", ""]
    sweep = ctx.frame("sweep.csv", ctx.headline)
    if sweep is not None and "t_inference" in sweep.columns:
        tmpc = sweep[sweep["method"] == "tmpc"]
        per_robot = tmpc.groupby("robot")["t_inference"].agg(["mean", "median"])
        medians = [
            f"{robot} {ms(per_robot.loc[robot, 'median'])} ms "
            f"(mean {ms(per_robot.loc[robot, 'mean'])})"
            for robot in ordered(per_robot.index, ROBOTS)
        ]
        lines += [
            f"Median inference per QP inside the sweep ({ctx.name(ctx.headline)} protocol): "
            + "; ".join(medians)
            + ".",
            "",
        ]
    lines += ctx.figure_of("latency", "latency per method and robot: median and p99")
    frame = ctx.csv("inference.csv")
    if frame is None:
        return lines + ctx.missing("inference.csv", "tmpc bench inference")
    return lines + _inference_table(frame)


#: Columns of ``inference.csv`` shown (those of :data:`tmpc.experiments.inference.COLUMNS`).
INFERENCE_COLUMNS = (
    "robot",
    "model",
    "backend",
    "scope",
    "batch1_median_us",
    "batch1_p90_us",
    "batch_size",
    "batch_per_instance_us",
)


def _inference_table(frame: pd.DataFrame) -> list[str]:
    shown = [c for c in INFERENCE_COLUMNS if c in frame.columns] or list(frame.columns)
    order = {r: i for i, r in enumerate(ROBOTS)}
    frame = frame.assign(_order=frame["robot"].map(order)).sort_values("_order", kind="stable")
    rows = [[_cell(row[c]) for c in shown] for _, row in frame.head(80).iterrows()]
    headers = [c.replace("_us", " [µs]") for c in shown]
    return [
        "`tmpc bench inference`: the whole `predictor.predict(θ)` call the pipeline makes per "
        "MPC step, one thread (`inference.csv`):",
        "",
        *table(headers, rows, "l" * 4),
    ]


def _cell(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.4g}"
    return str(value)
