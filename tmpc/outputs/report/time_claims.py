"""Report section 1: computation time, the paper's Fig. 1, 4 and 5, in two accountings.

Everything comes from ``speedups.csv`` (per robot × solver) and ``sweep.csv``
(per instance); the paper's times from :data:`tmpc.paper.TIMES`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.experiments.sweep import PIPELINE_METHODS
from tmpc.outputs.report.context import ReportContext, certified, ms, pct, table, times
from tmpc.outputs.schemas import PAPER_FIGURE, ROBOT_LABELS, ROBOTS, SOLVERS, ordered

__all__ = ["accounting_paragraph", "robot_tables", "timing_section"]


def _geomean(values: pd.Series) -> float:
    values = values.dropna()
    values = values[values > 0]
    return float(np.exp(np.log(values).mean())) if len(values) else float("nan")


def accounting_paragraph(speedups: pd.DataFrame, sweep: pd.DataFrame | None) -> list[str]:
    """Why the paper's formula and the end-to-end time differ, with the measured numbers."""
    formula, end = speedups.get("speedup_tmpc_paper"), speedups.get("speedup_tmpc")
    lines = [
        "Two accountings are reported side by side. **The paper's formula** "
        "α·t_RMPC + (1−α)(t_RMPC + t_MPC) (α: the fraction of test problems whose first "
        "reduced QP was accepted) counts only the solver: t_RMPC is the backend's time on the "
        "reduced QP and t_MPC its time on the full QP. It leaves out the model's inference, "
        "building the QP for θ, extracting the reduced QP and verifying the answer against "
        "every original constraint — all of which a controller pays at every step. **End to "
        "end** (`tmpc`) is the wall time of `TransformerMPC.solve`, and its baseline `full` "
        "includes building the QP too.",
        "",
    ]
    if formula is not None and end is not None:
        lines += [
            f"Over the {len(speedups)} robot × solver cells, the paper's formula gives a "
            f"geometric-mean speedup of {times(_geomean(formula))} (from "
            f"{times(formula.min())} to {times(formula.max())}); end to end it is "
            f"{times(_geomean(end))} (from {times(end.min())} to {times(end.max())}).",
            "",
        ]
    if sweep is not None:
        lines += _left_out(sweep)
    return lines


def _left_out(sweep: pd.DataFrame) -> list[str]:
    tmpc = sweep[(sweep["method"] == "tmpc") & certified(sweep)]
    parts = [c for c in ("t_inference", "t_build", "t_verify", "t_polish") if c in tmpc.columns]
    if not len(tmpc) or not parts:
        return []
    means = tmpc[parts].mean()
    left_out = float(means.sum())
    share = left_out / float(tmpc["time"].mean())
    return [
        f"What the formula leaves out, measured in the sweep (mean per QP over all robots and "
        f"solvers): inference {ms(means.get('t_inference'))} ms, QP building "
        f"{ms(means.get('t_build'))} ms, verification {ms(means.get('t_verify'))} ms"
        + (f", polishing {ms(means['t_polish'])} ms" if "t_polish" in means else "")
        + " — "
        f"{pct(share)} of the mean end-to-end TransformerMPC time.",
        "",
    ]


def machine_ratio(speedups: pd.DataFrame) -> float:
    """Geometric mean of (paper's full time / our solver-only full time) over the cells."""
    if "paper_mean_full" not in speedups or "mean_full_solver_only" not in speedups:
        return float("nan")
    return _geomean(speedups["paper_mean_full"] / speedups["mean_full_solver_only"])


def robot_tables(block: pd.DataFrame) -> list[str]:
    """The two timing tables of one robot (rows: solvers in the paper's order)."""
    block = block.set_index("solver").loc[ordered(block["solver"], SOLVERS)]
    robot = str(block["robot"].iloc[0])
    first = []
    for solver, row in block.iterrows():
        ref = paper.TIMES.get(robot, {}).get(str(solver))
        paper_alone, paper_tmpc = ref if ref else (np.nan, np.nan)
        ratio = row.get("speedup_tmpc_paper", np.nan) / (paper_alone / paper_tmpc)
        first.append(
            [solver, ms(paper_alone), ms(paper_tmpc), times(paper_alone / paper_tmpc),
             ms(row.get("mean_full_solver_only")), ms(row.get("mean_tmpc_paper")),
             times(row.get("speedup_tmpc_paper")), pct(row.get("alpha")), times(ratio)]
        )  # fmt: skip
    second = []
    for solver, row in block.iterrows():
        uncertified = sum(
            int(np.nan_to_num(float(row.get(f"failures_{m}", 0) or 0)))
            for m in (*PIPELINE_METHODS, "tmpc_paper")
        )
        second.append(
            [solver, ms(row.get("mean_full")), ms(row.get("mean_full_warm")),
             times(row.get("speedup_full_warm")), ms(row.get("mean_full_hot")),
             times(row.get("speedup_full_hot")), ms(row.get("mean_tmpc")),
             times(row.get("speedup_tmpc")), ms(row.get("mean_oracle")),
             times(row.get("speedup_oracle")), ms(row.get("mean_kkt")),
             times(row.get("speedup_kkt")), ms(row.get("mean_kkt_hot")),
             times(row.get("speedup_kkt_hot")), pct(row.get("tmpc_over_oracle")), uncertified]
        )  # fmt: skip
    return [
        "The paper's accounting (solver time only; mean times in ms; × is the paper-formula "
        "speedup):",
        "",
        *table(
            ["solver", "paper alone", "paper with TMPC", "paper ×", "ours alone",
             "ours tmpc_paper", "ours ×", "α", "ours × / paper ×"],
            first,
            "l",
        ),
        "End to end (mean times in ms; × is the ratio of mean times over `full`; `full_hot` is "
        "the backend's "
        "persistent workspace where it has one — DAQP's `Model`, qpOASES' hot start — and "
        "blank otherwise, as is `kkt_hot`, the analytic path falling back to that workspace; "
        "oracle/tmpc, the oracle's mean time ÷ TransformerMPC's, is how close the learned "
        "predictor comes to the true "
        "active set):",
        "",
        *table(
            ["solver", "full", "full_warm", "×", "full_hot", "×", "tmpc", "×", "oracle", "×",
             "kkt", "×", "kkt_hot", "×", "oracle/tmpc", "uncertified"],
            second,
            "l",
        ),
    ]  # fmt: skip


def timing_section(ctx: ReportContext) -> list[str]:
    """Section 1 of the report (per-solver discussion: :mod:`tmpc.outputs.report.per_solver`).

    The headline protocol gets one subsection per robot with its figure; the
    other protocol the same tables under one subsection.
    """
    lines = ["## 1. Computation time (the paper's Fig. 1, 4 and 5)", ""]
    speedups = ctx.frame("speedups.csv", ctx.headline)
    if speedups is None:
        return lines + ctx.missing("speedups.csv", "tmpc bench sweep")
    lines += [
        *ctx.figure_of(
            "pipeline", "TransformerMPC's pipeline (the counterpart of the paper's Fig. 2)"
        ),
        f"Headline protocol: {ctx.label(ctx.headline, long=True)}; the other protocols "
        "follow at the end of this section.",
        "",
        *accounting_paragraph(speedups, ctx.frame("sweep.csv", ctx.headline)),
    ]
    ratio = machine_ratio(speedups)
    if np.isfinite(ratio):
        lines += [
            f"The paper's full solves take {ratio:.2f}× our solver-only full solves "
            "(geometric mean over the cells): the machines, the problem sizes (see section 6) and "
            "the solver interfaces differ, so absolute times do not compare; speedups do.",
            "",
        ]
    for robot in ordered(speedups["robot"], ROBOTS):
        block = speedups[speedups["robot"] == robot]
        lines += [
            f"### {ROBOT_LABELS.get(robot, robot)} — the paper's Fig. {PAPER_FIGURE.get(robot)}",
            "",
            _count(block),
            "",
            *ctx.figure_of("times", f"{robot}: time per solver, ours vs the paper's", robot),
            *robot_tables(block),
        ]
    for protocol in [p for p in ctx.protocols("speedups.csv") if p != ctx.headline]:
        lines += _other_protocol(ctx, protocol)
    return lines


def _count(block: pd.DataFrame) -> str:
    n = int(block["n"].max()) if "n" in block else 0
    return f"Mean over {n} test problems per solver."


def _other_protocol(ctx: ReportContext, protocol: str) -> list[str]:
    speedups = ctx.frame("speedups.csv", protocol)
    assert speedups is not None  # listed by ctx.protocols
    formula, end = speedups.get("speedup_tmpc_paper"), speedups.get("speedup_tmpc")
    lines = [f"### Timings, {ctx.label(protocol, long=True)}", ""]
    if formula is not None and end is not None:
        lines += [
            f"Geometric-mean speedup over the {len(speedups)} cells: paper formula "
            f"{times(_geomean(formula))}, end to end {times(_geomean(end))}.",
            "",
        ]
    for robot in ordered(speedups["robot"], ROBOTS):
        block = speedups[speedups["robot"] == robot]
        lines += [
            f"**{ROBOT_LABELS.get(robot, robot)}.** {_count(block)}",
            "",
            *robot_tables(block),
        ]
    return lines
