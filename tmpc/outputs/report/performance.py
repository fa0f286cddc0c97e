"""Report sections 4 and 5: "no loss in performance" and nonlinear MPC.

Section 4 reads ``sweep.csv`` (certificates, ``|Δz|``, objective gaps),
``closed_loop.csv`` (trajectory gaps, through
:func:`tmpc.experiments.closed_loop.trajectory_gaps`) and ``solvers.csv`` (the
conformance table); section 5 reads ``nmpc.csv`` through
:func:`tmpc.experiments.nmpc.summarise` and embeds the figure ``tmpc bench nmpc``
drew.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc.experiments.sweep import PIPELINE_METHODS
from tmpc.outputs.figures import NMPC_STEM
from tmpc.outputs.report.context import ReportContext, certified, ms, number, pct, table, times
from tmpc.outputs.schemas import ROBOTS, SOLVERS, ordered

__all__ = ["nmpc_section", "no_loss_section"]


def _sweep_lines(ctx: ReportContext, sweep: pd.DataFrame) -> list[str]:
    ok = certified(sweep)
    rows = []
    for protocol in ctx.protocols("sweep.csv"):
        block = sweep[sweep["protocol"] == protocol]
        for method, answers in block.groupby("method", sort=False):
            good = answers[certified(answers)]
            rows.append(
                [ctx.name(protocol), method, len(answers), int((~certified(answers)).sum()),
                 number(good["dz"].max()) if "dz" in good else "–",
                 number(good["objective_gap"].max()) if "objective_gap" in good else "–"]
            )  # fmt: skip
    pipeline = sweep[sweep["method"].isin(PIPELINE_METHODS)]
    uncertified = int((~certified(pipeline)).sum())
    return [
        f"**The sweep.** {int(ok.sum())} of {len(sweep)} timed answers (both protocols) are "
        f"certified optimal for the original QP; TransformerMPC, the oracle and the analytic "
        f"path returned **{uncertified} uncertified answer{'' if uncertified == 1 else 's'}** (a "
        "pipeline that cannot certify even the full QP raises instead of answering, and the "
        "sweep records that as a failure row). Per protocol and method, the largest distance to "
        "the dataset's optimum, Δz = ‖z − z*‖∞ / max(1, ‖z*‖∞), and the largest relative "
        "objective gap, over certified answers:",
        "",
        *table(["protocol", "method", "answers", "uncertified", "max Δz", "max objective gap"],
               rows, "ll"),
    ]  # fmt: skip


def _closed_loop_lines(ctx: ReportContext, frame: pd.DataFrame) -> list[str]:
    from tmpc.experiments.closed_loop import trajectory_gaps

    gaps = trajectory_gaps(frame)
    rows = []
    for robot in ordered(gaps["robot"], ROBOTS):
        block = gaps[gaps["robot"] == robot]
        rows.append(
            [robot, len(block), number(block["max_state_gap"].max()),
             ms(block["mean_time_full"].mean()), ms(block["mean_time_tmpc"].mean()),
             times(block["mean_time_full"].mean() / block["mean_time_tmpc"].mean()),
             pct(block["fraction_reduced"].mean())]
        )  # fmt: skip
    lines = [
        "**Closed loop.** Each robot simulated on its own dynamics from the same initial states, "
        "once with the full QP and once with TransformerMPC on the same backend, with the "
        f"models of the {ctx.name(ctx.headline)} protocol (`closed_loop.csv`; mean solve time per "
        "step, × the ratio of the means). The trajectories agree to solver tolerance:",
        "",
        *table(
            ["robot", "episodes", "max state gap", "full [ms/step, mean]",
             "tmpc [ms/step, mean]", "× (ratio of means)",
             "steps answered by the first reduced QP"],
            rows,
            "l",
        ),
    ]  # fmt: skip
    for robot in ordered(gaps["robot"], ROBOTS):
        lines += ctx.figure_of("closed_loop", f"{robot} closed loop", robot)
    return lines


def _conformance_lines(frame: pd.DataFrame) -> list[str]:
    from tmpc.experiments.conformance import COLUMNS, summarise

    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        return [f"`solvers.csv` lacks the columns {', '.join(missing)}: regenerate it.", ""]
    summary = summarise(frame).set_index("solver")
    rows = [
        [solver, summary.loc[solver, "problems_certified"],
         pct(summary.loc[solver, "success_rate"]), number(summary.loc[solver, "median_solve_ms"]),
         number(summary.loc[solver, "median_iterations"]),
         int(summary.loc[solver, "known_exceptions"])]
        for solver in ordered(summary.index, SOLVERS)
    ]  # fmt: skip
    return [
        f"**Solver conformance.** Every backend on qpbenchmark's "
        f"{frame['problem'].nunique()} MPC problems (`solvers.csv`), each answer certified by "
        "tmpc's own KKT check (known exceptions: pairs listed in the tolerance table with "
        "their reason):",
        "",
        *table(
            ["solver", "problems certified", "solves certified", "median solve ms",
             "median iterations", "known exceptions"],
            rows,
            "l",
        ),
    ]  # fmt: skip


def no_loss_section(ctx: ReportContext) -> list[str]:
    """Section 4: certified answers, equal optima, equal closed loops."""
    lines = [
        '## 4. "No loss in performance"',
        "",
        "The paper verifies the reduced solution against the original constraints and falls back "
        "to the full MPC otherwise. tmpc checks more: the full KKT certificate of the original "
        "QP (feasibility of every row, stationarity, dual sign, complementarity, duality gap), "
        "with the reduced duals extended by zeros — the answer is then *the* optimum, not just "
        "a feasible point.",
        "",
    ]
    sweep = ctx.csv("sweep.csv")
    lines += (
        _sweep_lines(ctx, sweep)
        if sweep is not None
        else ctx.missing("sweep.csv", "tmpc bench sweep")
    )
    closed = ctx.csv("closed_loop.csv")
    if closed is None:
        lines += ctx.missing("closed_loop.csv", "tmpc bench closedloop")
    else:
        lines += _closed_loop_lines(ctx, closed)
    solvers = ctx.csv("solvers.csv")
    if solvers is None:
        lines += ctx.missing("solvers.csv", "tmpc bench solvers")
    else:
        lines += _conformance_lines(solvers)
    return lines


def nmpc_section(ctx: ReportContext) -> list[str]:
    """Section 5: the paper's NMPC claim (qualitative) beside ``nmpc.csv``."""
    lines = [
        "## 5. Nonlinear MPC and log-sum-exp merging (the paper's Section III-E)",
        "",
        "The paper claims, without a number, that TransformerMPC also accelerates nonlinear MPC, "
        "and that the constraints left after removal can be merged into one log-sum-exp "
        "constraint summed on the GPU. tmpc tests this on its own example (a unicycle among K "
        "disc obstacles, IPOPT; notebook 07).",
        "",
    ]
    frame = ctx.csv("nmpc.csv")
    if frame is None:
        return lines + ctx.missing("nmpc.csv", "tmpc bench nmpc")
    from tmpc.experiments.nmpc import summarise

    summary = summarise(frame)
    lines += [
        *ctx.figure(NMPC_STEM, "NMPC time vs number of obstacles", "tmpc bench nmpc"),
        "Per number of obstacles K and method: the mean and the median wall time per scene, "
        "each with its speedup over the full NMPC computed from the same statistic:",
        "",
        *_nmpc_table(summary, frame),
        *_nmpc_reasons(summary, ctx, frame),
    ]
    return lines


#: ``summarise`` column → heading of the NMPC table (the two speedups are added).
NMPC_COLUMNS = {
    "obstacles": "K", "method": "method", "device": "device", "n": "scenes",
    "mean_ms": "mean [ms]", "speedup": "× (ratio of means)", "median_ms": "median [ms]",
    "median_speedup": "× (ratio of medians)", "success_%": "success [%]",
    "kkt_%": "KKT points [%]", "kept": "kept obstacles (mean)", "worse_%": "worse [%]",
    "better_%": "better [%]",
}  # fmt: skip


def _nmpc_table(summary: pd.DataFrame, frame: pd.DataFrame) -> list[str]:
    """The NMPC summary with the speedup of medians beside the speedup of means."""
    full = frame[frame["method"] == "full"].groupby("obstacles")["seconds_total"].median()
    summary = summary.assign(
        median_speedup=1e3 * summary["obstacles"].map(full) / summary["median_ms"]
    )
    present = [c for c in NMPC_COLUMNS if c in summary.columns]
    rows = [
        [times(row[c]) if c.endswith("speedup") else _plain(row[c]) for c in present]
        for _, row in summary.iterrows()
    ]
    return table([NMPC_COLUMNS[c] for c in present], rows, "lll")


def _plain(value: object) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.4g}"
    return str(value)


def _feasibility_claim(frame: pd.DataFrame, k: int, method: str) -> str:
    """What ``nmpc.csv``'s ``feasible`` column says of ``method``'s answers at K = ``k``."""
    if "feasible" not in frame.columns:
        return "with feasibility not recorded in `nmpc.csv` (no `feasible` column)"
    rows = frame[(frame["obstacles"] == k) & (frame["method"] == method)]
    if rows.empty:
        return f"with no `{method}` answers at K = {k} in `nmpc.csv`"
    recorded = rows["feasible"].dropna()
    feasible = recorded.astype(str).str.lower().isin(["true", "1", "1.0"])
    infeasible, unrecorded = int((~feasible).sum()), len(rows) - len(recorded)
    if infeasible == 0 and unrecorded == 0:
        return "with every answer feasible for all K obstacles"
    claim = f"with {infeasible} of {len(rows)} answers **not feasible** for all K obstacles"
    return claim + (f" ({unrecorded} not verified)" if unrecorded else "")


def _nmpc_reasons(summary: pd.DataFrame, ctx: ReportContext, frame: pd.DataFrame) -> list[str]:
    k = int(summary["obstacles"].max())
    at_k = summary[summary["obstacles"] == k].set_index("method")

    def get(method: str, column: str) -> float:
        return float(at_k.loc[method, column]) if method in at_k.index else float("nan")

    info = ctx.inputs.run_info("nmpc_run") or {}
    gpu = (info.get("devices") or {}).get("cuda")
    text = (
        f"At K = {k} obstacles, learned removal answers {times(get('learned', 'speedup'))} "
        f"faster than the full NMPC (ratio of mean times), "
        f"{_feasibility_claim(frame, k, 'learned')} "
        f"and {pct(get('learned', 'kkt_%'), True)} of them KKT points of the full problem. "
        f"Merging by log-sum-exp after removal gives {times(get('learned+lse', 'speedup'))}; "
        f"only {pct(get('learned+lse', 'kkt_%'), True)} of merged answers are KKT points of the "
        "full problem, because the merged set is strictly inside the original one (the paper "
        "states the opposite inclusion; LSE_β ≥ max), which makes merged answers conservative, "
        f"{_feasibility_claim(frame, k, 'learned+lse')}. The non-convex NMPC has several local "
        "optima, so objective gaps occur both ways (worse_%, better_%)."
    )
    text += (
        f" GPU: {gpu}."
        if gpu
        else " This run had no GPU, so the paper's GPU summation is "
        "measured on the CPU only (the `-torch` methods)."
    )
    return [text, ""]
