"""Report section 1, continued: why the speedup differs per solver, one explanation per family.

The seven backends fall into three families of algorithms (:data:`ALGORITHMS`,
:data:`FAMILIES`). Each family gets one paragraph: how its algorithm spends its
time (prose), then its measured numbers on the headline protocol, computed
here from ``sweep.csv`` (iterations and solver time per iteration of the full
QP, of the QP reduced to the true active set and of TransformerMPC; the
iterations of the full QP given the predicted solution) and ``speedups.csv``
(paper-formula speedups beside the paper's). A table gives each backend's own
numbers and what its adapter passes as a start (the flags
``uses_primal_start``, ``uses_dual_start``, ``uses_working_set`` of
:class:`tmpc.solvers.SolverAdapter`; the reasons are in each adapter's docstring).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc.outputs.report.context import ReportContext, number, pct, table, times
from tmpc.outputs.schemas import SOLVERS, ordered

__all__ = ["ALGORITHMS", "FAMILIES", "family_numbers", "geomean", "solver_reasons"]

#: Algorithm of each backend (as tmpc's adapter runs it) and its family.
ALGORITHMS: dict[str, tuple[str, str]] = {
    "cvxopt": ("primal-dual interior point", "interior"),
    "daqp": ("dual active set", "active"),
    "ecos": ("interior point on the QP cast as a second-order cone program", "interior"),
    "highs": ("primal active set, HiGHS's default QP solver", "active"),
    "piqp": ("proximal interior point", "interior"),
    "proxqp": ("proximal augmented Lagrangian", "lagrangian"),
    "qpoases": ("online active set, parametric in θ", "active"),
}

#: Family → (heading, how its algorithm spends its time).
FAMILIES: dict[str, tuple[str, str]] = {
    "active": (
        "Active-set methods",
        "An active-set method changes its working set by one row per iteration and factorises "
        "only the rows in it; the rows that stay inactive are only checked for violation. "
        "Removing them therefore saves those checks and the iterations spent on rows that "
        "enter and leave again; what saves most is a working set that starts at the optimum's, "
        "which tmpc passes where the backend accepts one. When the optimum has few active rows, "
        "a cold start from the empty working set is already short, and the reduction has "
        "little to gain.",
    ),
    "interior": (
        "Interior-point methods",
        "An interior-point method keeps every inequality in every iteration: each one "
        "factorises a system with a block per row, and the iterations drive every row's "
        "complementarity to zero at once. Removing rows makes each iteration cheaper and "
        "leaves fewer pairs to drive to zero; a primal start helps little, because the "
        "iterates must stay strictly inside the constraints. PIQP is an interior-point method "
        "on a proximally regularised problem (which keeps its factorisations well posed).",
    ),
    "lagrangian": (
        "Augmented Lagrangian",
        "A proximal augmented-Lagrangian method factorises a system over the rows it currently "
        "treats as active and needs more outer iterations the farther its start, primal and "
        "dual, is from the optimum; removing rows shrinks every factorisation, and a predicted "
        "primal start shortens the iterations.",
    ),
}


def geomean(values: pd.Series | None) -> float:
    """Geometric mean of the positive finite values (NaN when there are none)."""
    if values is None:
        return float("nan")
    values = pd.to_numeric(values, errors="coerce").dropna()
    values = values[values > 0]
    return float(np.exp(np.log(values).mean())) if len(values) else float("nan")


def _cell_ratios(sweep: pd.DataFrame, over: str, under: str, column: str) -> pd.Series:
    """Per (robot, solver) cell: mean ``column`` of method ``over`` ÷ that of ``under``
    (cells where either mean is not positive are left out)."""
    rows = sweep[sweep["method"].isin((over, under))]
    if column not in rows.columns or rows.empty:
        return pd.Series(dtype=float)
    values = pd.to_numeric(rows[column], errors="coerce")
    means = values.groupby([rows["robot"], rows["solver"], rows["method"]]).mean().unstack()
    if over not in means.columns or under not in means.columns:
        return pd.Series(dtype=float)
    ratio = means[over] / means[under]
    return ratio[(means[over] > 0) & (means[under] > 0)]


def _reduced_time(sweep: pd.DataFrame) -> pd.DataFrame:
    """``sweep`` with ``t_backend``: the backend's own time (full: ``t_solve``; reduced
    methods: ``t_reduced_adapter``)."""
    full = sweep["method"].isin(("full", "full_warm"))
    reduced = pd.to_numeric(sweep.get("t_reduced_adapter"), errors="coerce")
    return sweep.assign(
        t_backend=pd.to_numeric(sweep["t_solve"], errors="coerce").where(full, reduced)
    )


def family_numbers(speedups: pd.DataFrame, sweep: pd.DataFrame | None, protocol: str) -> str:
    """The measured sentence of one family (``speedups`` and ``sweep``: its solvers only)."""
    formula = speedups.get("speedup_tmpc_paper", pd.Series(np.nan, index=speedups.index))
    reference = speedups.get("paper_speedup", pd.Series(np.nan, index=speedups.index))
    reached = int((formula >= reference).sum())
    text = (
        f"Measured on the {protocol} protocol over {len(speedups)} solver × robot cells "
        f"(geometric means over the cells): paper-formula speedup {times(geomean(formula))} "
        f"(cells from {times(formula.min())} to {times(formula.max())}) against the paper's "
        f"{times(geomean(reference))}, the paper's reached in {reached} of {len(speedups)}; "
        f"end-to-end speedup {times(geomean(speedups.get('speedup_tmpc')))}."
    )
    if sweep is None or "iterations" not in sweep.columns or "t_solve" not in sweep.columns:
        return text
    timed = _reduced_time(sweep)
    iterations = _cell_ratios(timed, "full", "oracle", "iterations")
    seconds = _cell_ratios(timed, "full", "oracle", "t_backend")
    warm = _cell_ratios(timed, "full", "full_warm", "iterations")
    return text + (
        f" The full QP takes {number(geomean(iterations))} times the iterations and "
        f"{number(geomean(seconds))} times the solver time of the QP reduced to the true active "
        f"set ({len(iterations)} cells with iterations on both); started from the predicted "
        f"solution (`full_warm`), it takes {number(1 / geomean(warm))} times the iterations of "
        "a cold start."
    )


def _iterations(sweep: pd.DataFrame | None, solver: str) -> str:
    """Mean iterations per solve of ``solver``: full → true active set → TransformerMPC."""
    if sweep is None or "iterations" not in sweep.columns:
        return "–"
    rows = sweep[sweep["solver"] == solver]
    means = pd.to_numeric(rows["iterations"], errors="coerce").groupby(rows["method"]).mean()
    return " → ".join(number(means.get(m, np.nan)) for m in ("full", "oracle", "tmpc"))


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


def _passes(flags: dict[str, bool] | None) -> str:
    if flags is None:
        return "(adapter not installed here)"
    used = [name for name, value in flags.items() if value]
    return ", ".join(used) if used else "nothing"


def _warm_share(sweep: pd.DataFrame | None, solver: str) -> str:
    """Share of ``full_warm`` solves whose backend used the start it was given."""
    if sweep is None or "warm_start_used" not in sweep.columns:
        return "–"
    rows = sweep[(sweep["solver"] == solver) & (sweep["method"] == "full_warm")]
    used = rows["warm_start_used"].astype(str).str.lower().eq("true")
    return pct(used.mean()) if len(rows) else "–"


def _solver_table(speedups: pd.DataFrame, sweep: pd.DataFrame | None) -> list[str]:
    flags = _adapter_flags()
    rows = []
    for solver in ordered(speedups["solver"], SOLVERS):
        block = speedups[speedups["solver"] == solver]
        pairs = block[["speedup_tmpc_paper", "paper_speedup"]].dropna()
        wins = int((pairs["speedup_tmpc_paper"] >= pairs["paper_speedup"]).sum())
        algorithm, _ = ALGORITHMS.get(solver, ("unknown algorithm", ""))
        rows.append(
            [solver, algorithm, _passes(flags.get(solver)), _warm_share(sweep, solver),
             _iterations(sweep, solver), times(geomean(block["speedup_tmpc_paper"])),
             times(geomean(block["paper_speedup"])), f"{wins} of {len(pairs)}",
             times(geomean(block.get("speedup_tmpc")))]
        )  # fmt: skip
    return table(
        ["solver", "algorithm", "adapter passes as a start", "start used in `full_warm`",
         "mean iterations: full → true set → tmpc",
         "paper-formula × (geometric mean over robots)", "paper's × (geometric mean)",
         "robots where ours ≥ paper's", "end-to-end × (geometric mean)"],
        rows,
        "lllll",
    )  # fmt: skip


def solver_reasons(ctx: ReportContext) -> list[str]:
    """Per family: how the algorithm spends its time and its measured numbers; per solver
    a table."""
    speedups = ctx.frame("speedups.csv", ctx.headline)
    if speedups is None:
        return []
    sweep = ctx.frame("sweep.csv", ctx.headline)
    lines = [
        "### Why the speedup differs per solver",
        "",
        "qpsolvers, the common Python interface to these solvers (used by qpbenchmark, which the "
        "paper cites), drops warm starts for several backends — it warns, or says nothing "
        "without `verbose`. tmpc calls every backend directly through its own adapter, whose "
        "docstring (`tmpc/solvers/<name>_.py`) records what the backend really consumes. "
        f"Per backend, on the {ctx.name(ctx.headline)} protocol:",
        "",
        *_solver_table(speedups, sweep),
    ]
    for family, (heading, how) in FAMILIES.items():
        members = [s for s in ordered(speedups["solver"], SOLVERS) if ALGORITHMS[s][1] == family]
        if not members:
            continue
        names = ", ".join(f"{s} ({ALGORITHMS[s][0]})" for s in members)
        block = speedups[speedups["solver"].isin(members)]
        rows = sweep[sweep["solver"].isin(members)] if sweep is not None else None
        numbers = family_numbers(block, rows, ctx.name(ctx.headline))
        lines += [f"**{heading}: {names}.** {how} {numbers}", ""]
    return lines
