"""Report section 1, continued: per-solver reasons, the fastest solver, where the time goes.

The facts about each backend's warm start come from the adapters themselves
(:class:`tmpc.solvers.SolverAdapter` flags ``uses_primal_start``,
``uses_dual_start``, ``uses_working_set``; the reasons are in each adapter's
docstring) and from the sweep (``warm_start_used`` of the ``full_warm`` rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc.outputs.figures import stem
from tmpc.outputs.figures.solve_times import STAGES
from tmpc.outputs.report.context import ReportContext, ms, pct, table, times
from tmpc.outputs.schemas import ROBOTS, SOLVERS, ordered

__all__ = ["ALGORITHMS", "breakdown_section", "fastest", "fastest_section", "solver_reasons"]

#: Algorithm of each backend and its family (interior, active, lagrangian).
ALGORITHMS: dict[str, tuple[str, str]] = {
    "cvxopt": ("primal-dual interior point", "interior"),
    "daqp": ("dual active set", "active"),
    "ecos": ("conic interior point", "interior"),
    "highs": ("active set (HiGHS's QP solver)", "active"),
    "piqp": ("proximal interior point", "interior"),
    "proxqp": ("proximal augmented Lagrangian", "lagrangian"),
    "qpoases": ("online active set", "active"),
}

_FAMILY_REASON = {
    "interior": (
        "Every interior-point iteration factorises a system with a block for each inequality "
        "row, and the number of iterations hardly depends on which rows end up active; removing "
        "rows makes every iteration cheaper, so the gain follows the reduction. The method "
        "cannot use a working set, and a primal start helps little because its iterates must "
        "stay in the interior."
    ),
    "active": (
        "An active-set method's work is the number of working-set changes, each a cheap "
        "factorisation update; rows inactive at the optimum are only checked, never factorised. "
        "Removing them therefore saves little per iteration; what saves changes is a good "
        "initial working set, which tmpc passes (the rows predicted active with probability "
        "≥ 0.5). When the full problem's optimum has few active rows, a cold start from an "
        "empty working set is already cheap and the reduction has little to gain."
    ),
    "lagrangian": (
        "An augmented-Lagrangian iteration costs a factorisation whose size grows with the rows "
        "it treats as active and its iteration count with the distance of the start from the "
        "optimum; removing rows and starting from a predicted primal point both help, in "
        "proportions that depend on the problem."
    ),
}


def _adapter_flags() -> dict[str, dict[str, bool]]:
    """``uses_primal_start`` / ``uses_dual_start`` / ``uses_working_set`` per registered solver."""
    from tmpc.solvers import available_solvers
    from tmpc.solvers.base import registered

    available_solvers()
    return {
        name: {
            "primal": bool(cls.uses_primal_start),
            "dual": bool(cls.uses_dual_start),
            "working set": bool(cls.uses_working_set),
        }
        for name, cls in registered().items()
    }


def _warm_sentence(solver: str, flags: dict[str, bool] | None, sweep: pd.DataFrame | None) -> str:
    if flags is None:
        return "Its adapter is not installed here."
    names = {"primal": "a primal start", "dual": "a dual start", "working set": "a working set"}
    used = [names[name] for name, value in flags.items() if value]
    text = (
        f"Its adapter passes it {' and '.join(used)}"
        if used
        else "It takes no starting point at all (nothing is passed)"
    )
    if sweep is not None and "warm_start_used" in sweep.columns:
        rows = sweep[(sweep["solver"] == solver) & (sweep["method"] == "full_warm")]
        if len(rows):
            share = rows["warm_start_used"].astype(str).str.lower().eq("true").mean()
            text += (
                f"; given the predicted z* alone on the full QP (`full_warm`), the backend used "
                f"it in {pct(share)} of the solves"
            )
    return text + "."


def _comparison(block: pd.DataFrame) -> str:
    """How often our formula speedup beats the paper's for one solver."""
    if "paper_speedup" not in block or "speedup_tmpc_paper" not in block:
        return ""
    pairs = block[["speedup_tmpc_paper", "paper_speedup"]].dropna()
    wins = int((pairs["speedup_tmpc_paper"] >= pairs["paper_speedup"]).sum())
    return f"Ours reaches the paper's speedup on {wins} of {len(pairs)} robots. "


def solver_reasons(ctx: ReportContext) -> list[str]:
    """Per solver: our speedups beside the paper's, the warm-start facts, the reason."""
    speedups = ctx.csv("speedups.csv")
    if speedups is None:
        return []
    sweep = ctx.csv("sweep.csv")
    flags = _adapter_flags()
    lines = [
        "### Why the speedup differs per solver",
        "",
        "qpsolvers, the common Python interface to these solvers (used by qpbenchmark, which the "
        "paper cites), drops warm starts for several backends — it warns, or says nothing "
        "without `verbose`. tmpc calls every backend directly through its own adapter, whose "
        "docstring (`tmpc/solvers/<name>_.py`) records what the backend really consumes.",
        "",
    ]
    for solver in ordered(speedups["solver"], SOLVERS):
        algorithm, family = ALGORITHMS.get(solver, ("unknown algorithm", ""))
        block = speedups[speedups["solver"] == solver]
        cells = []
        for robot in ordered(block["robot"], ROBOTS):
            row = block[block["robot"] == robot].iloc[0]
            cells.append(
                f"{robot} {times(row.get('speedup_tmpc_paper'))} (paper "
                f"{times(row.get('paper_speedup'))}, end to end {times(row.get('speedup_tmpc'))})"
            )
        lines += [
            f"- **{solver}** ({algorithm}): paper's formula " + "; ".join(cells) + ". "
            + _comparison(block) + _warm_sentence(solver, flags.get(solver), sweep) + " "
            + _FAMILY_REASON.get(family, ""),
        ]  # fmt: skip
    return [*lines, ""]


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
    speedups = ctx.csv("speedups.csv")
    lines = ["### Why not just use the fastest solver?", ""]
    if speedups is None:
        return lines + ctx.missing("speedups.csv", "tmpc bench sweep")
    rows = []
    for robot, best in fastest(speedups).items():
        (full_solver, full), (hot_solver, hot) = best["full"], best["full_hot"]
        (tmpc_solver, tmpc), (oracle_solver, oracle) = best["tmpc"], best["oracle"]
        (kkt_solver, kkt), (kkt_hot_solver, kkt_hot) = best["kkt"], best["kkt_hot"]
        rows.append(
            [robot, f"{full_solver} {ms(full)}", f"{hot_solver} {ms(hot)}",
             f"{tmpc_solver} {ms(tmpc)}", times(full / tmpc), times(hot / tmpc),
             f"{oracle_solver} {ms(oracle)}", times(full / oracle), f"{kkt_solver} {ms(kkt)}",
             times(full / kkt), times(hot / kkt), f"{kkt_hot_solver} {ms(kkt_hot)}",
             times(full / kkt_hot), times(hot / kkt_hot)]
        )  # fmt: skip
    return [
        *lines,
        "A practitioner would first switch to the fastest solver, and run it the way its "
        "authors recommend inside an MPC loop. Per robot, the fastest plain full solve (end to "
        "end: build + solve), cold and with the backend's persistent workspace (`full_hot`), "
        "against TransformerMPC end to end with its best backend (times in ms; × over the "
        "fastest cold full, and over the fastest hot full where marked; `kkt_hot` is the "
        "analytic path falling back to the full QP in the persistent workspace, started from "
        "the predicted working set):",
        "",
        *table(
            [
                "robot",
                "fastest full",
                "fastest full_hot",
                "best tmpc",
                "× cold",
                "× hot",
                "best oracle",
                "× cold",
                "best kkt",
                "× cold",
                "× hot",
                "best kkt_hot",
                "× cold",
                "× hot",
            ],
            rows,
            "lll",
        ),
    ]


def _path_shares(block: pd.DataFrame) -> str:
    shares = block["path"].value_counts(normalize=True)
    return ", ".join(f"{path} {pct(share)}" for path, share in shares.items())


def breakdown_section(ctx: ReportContext) -> list[str]:
    """Mean stage times of TransformerMPC per robot × solver, and how answers were obtained."""
    sweep = ctx.csv("sweep.csv")
    lines = ["### Where TransformerMPC's time goes", ""]
    if sweep is None:
        return lines + ctx.missing("sweep.csv", "tmpc bench sweep")
    tmpc = sweep[sweep["method"] == "tmpc"]
    stages = [s for s in STAGES if s in tmpc.columns]
    rows: list[list[Any]] = []
    for (robot, solver), block in tmpc.groupby(["robot", "solver"], sort=False):
        means = block[stages].mean()
        rows.append([robot, solver, *(ms(means[s]) for s in stages), _path_shares(block)])
    order = {r: i for i, r in enumerate(ROBOTS)}
    rows.sort(key=lambda r: (order.get(r[0], 99), SOLVERS.index(r[1]) if r[1] in SOLVERS else 99))
    return [
        *lines,
        *ctx.figure(stem("breakdown"), "time per stage of TransformerMPC"),
        "Mean ms per QP of each stage (`sweep.csv`, method `tmpc`), and how the answers were "
        "obtained (reduced: first reduced QP accepted; repaired: after adding violated rows; "
        "full: fallback):",
        "",
        *table(["robot", "solver", *(STAGES[s] for s in stages), "answers"], rows, "ll"),
    ]


def inference_section(ctx: ReportContext) -> list[str]:
    """The predictor's latency (``inference.csv``) and what the sweep measured in the loop."""
    lines = ["### Inference latency", ""]
    sweep = ctx.csv("sweep.csv")
    if sweep is not None and "t_inference" in sweep.columns:
        tmpc = sweep[sweep["method"] == "tmpc"]
        per_robot = tmpc.groupby("robot")["t_inference"].agg(["mean", "median"])
        medians = [
            f"{robot} {ms(per_robot.loc[robot, 'median'])} ms "
            f"(mean {ms(per_robot.loc[robot, 'mean'])})"
            for robot in ordered(per_robot.index, ROBOTS)
        ]
        lines += ["Median inference per QP inside the sweep: " + "; ".join(medians) + ".", ""]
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
