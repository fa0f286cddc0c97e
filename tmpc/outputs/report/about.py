"""Report: the summary of claims, the robots, the machine and provenance, limitations.

The robots' sizes are read from the robot registry (:func:`tmpc.robots.load`
with default configs) and the dataset cards; the machine, versions, dates and
commits from the ``run.json`` files (:mod:`tmpc.provenance`); the wall time of
``./reproduce.sh`` from ``results/reproduce_time.json``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.errors import TmpcError
from tmpc.experiments.sweep import PIPELINE_METHODS
from tmpc.outputs.figures.learning import reduction_values
from tmpc.outputs.report.claims import test_rows
from tmpc.outputs.report.context import ReportContext, certified, number, pct, table, times
from tmpc.outputs.schemas import ROBOTS, ordered

__all__ = ["limitations_section", "provenance_section", "robots_section", "summary_section"]

#: run.json folders of the results, in the order they are listed.
RUN_FOLDERS = ("sweep_run", "closed_loop_run", "nmpc_run", "solvers_run")


def _span(values: pd.Series) -> str:
    values = values.dropna()
    if not len(values):
        return "–"
    return f"{times(values.min())}–{times(values.max())}"


def summary_section(ctx: ReportContext) -> list[str]:
    """One row per claim: the paper's figure, ours, where the details are."""
    rows: list[list[str]] = []
    speedups = ctx.csv("speedups.csv")
    for robot in ordered(speedups["robot"] if speedups is not None else [], ROBOTS):
        block = speedups[speedups["robot"] == robot]  # type: ignore[index]
        rows.append(
            [f"time, {robot} (speedup range over 7 solvers)", _span(block["paper_speedup"]),
             f"formula {_span(block['speedup_tmpc_paper'])}; end to end "
             f"{_span(block['speedup_tmpc'])}", "§1"]
        )  # fmt: skip
    if speedups is not None:
        rows += _fastest_rows(speedups)
    reduction = reduction_values(ctx.csv("accuracy.csv"), speedups, ctx.cards)
    for _, row in reduction.iterrows():
        rows.append(
            [f"reduction, {row['robot']}", pct(row["paper"], True),
             pct(row.get("predicted", row.get("sweep", np.nan)), True), "§2"]
        )  # fmt: skip
    accuracy = ctx.csv("accuracy.csv")
    if accuracy is not None:
        half = test_rows(accuracy)
        half = half[
            (half["model"] == "transformer") & (half["threshold_kind"].astype(str) == "0.5")
        ]
        half = half.set_index("robot").loc[ordered(half["robot"], ROBOTS)].reset_index()
        for _, row in half.iterrows():
            rows.append(
                [f"transformer exact accuracy, {row['robot']}",
                 pct(paper.ACCURACY["transformer"].get(str(row["robot"]), np.nan), True),
                 pct(row["exact_accuracy"]), "§3"]
            )  # fmt: skip
    sweep = ctx.csv("sweep.csv")
    if sweep is not None:
        pipeline = sweep[sweep["method"].isin(PIPELINE_METHODS)]
        bad = int((~certified(pipeline)).sum())
        rows.append(
            [
                "no loss: uncertified TransformerMPC answers",
                "(not stated)",
                f"{bad} of {len(pipeline)}",
                "§4",
            ]
        )
    rows += _loop_rows(ctx)
    if not rows:
        return ["## Summary", "", "*No results yet: run `./reproduce.sh`.*", ""]
    return [
        "## Summary",
        "",
        *table(["claim", "paper", "ours", "details"], rows, "lll"),
    ]


def _fastest_rows(speedups: pd.DataFrame) -> list[list[str]]:
    """Summary rows: the best TransformerMPC backend against the fastest plain solver."""
    from tmpc.outputs.report.per_solver import fastest

    rows = []
    for robot, best in fastest(speedups).items():
        (full_solver, full), (hot_solver, hot) = best["full"], best["full_hot"]
        (tmpc_solver, tmpc), (kkt_solver, kkt) = best["tmpc"], best["kkt"]
        hot_solver_kkt, hot_kkt = best["kkt_hot"]
        if np.isfinite(hot_kkt) and not hot_kkt >= kkt:
            kkt_solver, kkt = f"{hot_solver_kkt}, hot fallback", hot_kkt
        hot_text = f"; over {hot_solver} hot {times(hot / tmpc)} / {times(hot / kkt)}"
        rows.append(
            [f"end to end over the fastest plain solver, {robot}", "(not compared)",
             f"tmpc ({tmpc_solver}) {times(full / tmpc)}, analytic ({kkt_solver}) "
             f"{times(full / kkt)} over {full_solver} cold"
             + (hot_text if np.isfinite(hot) else ""), "§1"]
        )  # fmt: skip
    return rows


def _loop_rows(ctx: ReportContext) -> list[list[str]]:
    """Summary rows of the closed loops and of the NMPC benchmark."""
    rows = []
    closed = ctx.csv("closed_loop.csv")
    if closed is not None:
        from tmpc.experiments.closed_loop import trajectory_gaps

        gap = trajectory_gaps(closed)["max_state_gap"].max()
        rows.append(["no loss: largest closed-loop state gap", "(not stated)", number(gap), "§4"])
    nmpc = ctx.csv("nmpc.csv")
    if nmpc is not None:
        from tmpc.experiments.nmpc import summarise

        summary = summarise(nmpc)
        k = summary["obstacles"].max()
        learned = summary[(summary["obstacles"] == k) & (summary["method"] == "learned")]
        value = times(learned["speedup"].iloc[0]) if len(learned) else "–"
        rows.append([f"NMPC speedup, learned removal, K = {k}", "(no number)", value, "§5"])
    return rows


def _robot_row(name: str, card: dict[str, Any] | None) -> list[str]:
    states, inputs = paper.ROBOT_DIMENSIONS.get(name, (np.nan, np.nan))
    try:
        from tmpc.robots import load

        robot = load(name)
        ours = f"{robot.nx} / {robot.nu}"  # type: ignore[attr-defined]
        horizon = str(getattr(robot, "horizon", "–"))
    except (TmpcError, AttributeError):
        ours, horizon = "–", "–"
    problem = (card or {}).get("problem", {})
    stats = (card or {}).get("active_sets", {})
    stored = (card or {}).get("instances", {}).get("stored", "–")
    return [
        name, f"{states} / {inputs}", ours, horizon,
        f"{problem.get('n_variables', '–')}, {problem.get('n_rows', '–')}, "
        f"{problem.get('n_params', '–')}",
        str(stored), number(stats.get("mean_active")), pct(stats.get("fraction_empty")),
        str(stats.get("distinct_active_sets", "–")),
    ]  # fmt: skip


def robots_section(ctx: ReportContext) -> list[str]:
    """Section 6: the three MPC problems, ours beside the paper's statement."""
    rows = [_robot_row(name, ctx.cards.get(name)) for name in ROBOTS]
    upkie = ctx.cards.get("upkie", {}).get("problem", {})
    return [
        "## 6. The robots",
        "",
        *table(
            ["robot", "paper: states / inputs", "ours: states / inputs", "horizon",
             "QP n, m, d", "dataset instances", "mean active rows", "empty active set",
             "distinct active sets"],
            rows,
            "l",
        ),
        "The paper's Upkie has \"15 states and 7 control inputs\", citing the ProxQP paper and "
        "qpbenchmark; no public Upkie model has that size. Every public Upkie MPC — Upkie's "
        "balancer, the ProxQP paper's benchmark and qpbenchmark's WHLIPBAL problems — is the "
        "4-state, 1-input wheeled inverted pendulum, which is what tmpc uses (WHLIPBAL "
        "parameters, `mpc_qpbenchmark/PROVENANCE.md`; tmpc's Upkie reproduces WHLIPBAL0's "
        f"P, G, h). Its condensed QP has {upkie.get('n_variables', '–')} variables and "
        f"{upkie.get('n_rows', '–')} rows. Crazyflie follows TinyMPC's hover model and Atlas "
        "ReLU-QP's one-foot balancing export (see the dataset cards).",
        "",
    ]  # fmt: skip


def _runs(ctx: ReportContext) -> list[tuple[str, dict[str, Any]]]:
    runs = [(f"results/{f}", info) for f in RUN_FOLDERS if (info := ctx.inputs.run_info(f))]
    inference = ctx.inputs.json("inference.run.json")
    if inference is not None:
        runs.append(("results/inference.run.json", inference))
    for robot, card in ctx.cards.items():
        if isinstance(card.get("provenance"), dict):
            runs.append((f"dataset {robot}", card["provenance"]))
    return runs


def provenance_section(ctx: ReportContext) -> list[str]:
    """Section 7: their machine and ours, versions, dates, commits, total wall time."""
    runs = _runs(ctx)
    lines = ["## 7. Machine, versions, provenance", ""]
    lines.append(f"- The paper's machine: {paper.MACHINE}.")
    if runs:
        cpus = sorted({f"{r.get('cpu', '?')} ({r.get('cpu_count', '?')} cores)" for _, r in runs})
        lines.append(f"- Ours: {'; '.join(cpus)}; timings single-threaded (BLAS and PyTorch).")
    timing = ctx.inputs.json("reproduce_time.json")
    if timing and "seconds" in timing:
        lines.append(
            f"- `./reproduce.sh` ({timing.get('mode', '?')} mode) took "
            f"{float(timing['seconds']) / 60:.1f} min of wall time."
        )
    else:
        lines.append("- `./reproduce.sh` wall time: not recorded (`results/reproduce_time.json`).")
    lines.append("")
    if not runs:
        return [*lines, "*No `run.json` found in the results.*", ""]
    rows = [[name, r.get("date", "–"), f"`{r.get('git_commit', '–')}`"] for name, r in runs]
    lines += table(["output", "date", "commit"], rows, "lll")
    packages = runs[0][1].get("packages", {})
    lines += ["Package versions (" + runs[0][0] + "): "]
    lines[-1] += ", ".join(f"{k} {v}" for k, v in packages.items()) + "."
    return [*lines, ""]


def limitations_section(ctx: ReportContext) -> list[str]:
    """Section 8: what this reproduction cannot say."""
    speedups = ctx.csv("speedups.csv")
    n = int(speedups["n"].min()) if speedups is not None and "n" in speedups else None
    items = [
        "The paper's problems are not published; ours are public models of the same robots "
        "(section 6), so per-robot numbers compare in kind, not digit for digit.",
        "Timings come from a shared machine (see section 7) with BLAS and PyTorch pinned to one "
        "thread; medians of repeated solves per instance, means over instances. Small times "
        "(tens of microseconds) carry Python call overheads the paper's numbers may not.",
        'The paper does not say how α counts "predicted correctly"; tmpc\'s α is the share of '
        "problems whose first reduced QP was accepted by the certificate (i.e. covered), which "
        "is what the formula needs.",
        "The paper's accuracy metric is undefined (section 3); the exact-set reading is the "
        "strictest one.",
        "Linear-MPC inference and solves run on the CPU; the GPU is only used, when present, "
        "in the NMPC benchmark.",
    ]
    if n is not None:
        items.insert(1, f"At least {n} test problems per robot × solver cell (the paper: 500).")
    return ["## 8. Limitations", "", *(f"- {item}" for item in items), ""]
