"""Report: the paper's accounting on the condensed and the sparse QP, and the oracle's ceiling.

A pure function of ``results/accounting.csv`` (``tmpc bench accounting``,
:mod:`tmpc.experiments.accounting`) and of the paper's times
(:data:`tmpc.paper.TIMES`). For each protocol measured (headline first) it
renders two tables — the condensed form (tmpc's QP, inputs only) and the
sparse form (the paper's ``A y = b, C y ≤ d``) — with, per robot and solver,
the solver-only times, the paper-formula speedup of the trained predictor, the
oracle's ceiling (true active set) and the paper's speedup, and a generated
sentence naming the paper's claims that exceed the ceiling.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tmpc import paper
from tmpc.outputs.report.context import ms, table, times
from tmpc.outputs.schemas import PROTOCOL_LABELS, ROBOTS, SOLVERS, Inputs, ordered

__all__ = ["FORM_TITLES", "accounting_section", "claims_above_ceiling"]

#: Forms of ``accounting.csv`` → their table titles, in the order shown.
FORM_TITLES = {
    "condensed": "Condensed form (tmpc's QP: the inputs only, states eliminated)",
    "sparse": "Sparse form (the paper's QP: inputs and states, the dynamics as equalities)",
}

_HEADERS = ("robot", "solver", "variables / equalities / rows", "full ms", "reduced ms",
            "oracle ms", "× paper formula", "× oracle ceiling", "× paper",
            "paper's full ms")  # fmt: skip


def accounting_section(results: Path) -> str:
    """The section's Markdown (a sentence saying how to measure it when the CSV is absent)."""
    frame = Inputs(results).csv("accounting.csv")
    lines = ["### The paper's accounting on both forms, and the oracle's ceiling", ""]
    if frame is None:
        lines += [f"*Not measured yet: `{results.name}/accounting.csv` does not exist (it is "
                  "written by `tmpc bench accounting`).*", ""]  # fmt: skip
        return "\n".join(lines)
    lines += [
        "Solver time only, as the paper counts it: *full* is the backend on the full QP "
        "(t_MPC); *reduced* is the QP of the rows the transformer keeps, solved by the same "
        "backend, plus t_MPC whenever its answer does not certify on the full QP "
        "(α·t_RMPC + (1−α)(t_RMPC + t_MPC)); *oracle* is the same with the true active set, "
        "the best of handing it to the backend as the loop does or solving its rows cold. "
        "No predictor can beat the oracle in this accounting: its speedup is the ceiling of "
        "the paper's. Means over the test instances; speedups are ratios of the means.",
        "",
    ]
    frame = frame.assign(protocol=frame["protocol"].astype(str))
    for protocol in ordered(frame["protocol"], tuple(PROTOCOL_LABELS)):
        block = frame[frame["protocol"] == protocol]
        lines += [f"#### Protocol: {PROTOCOL_LABELS.get(protocol, protocol)}", ""]
        for form, title in FORM_TITLES.items():
            rows = block[block["form"] == form]
            if len(rows):
                lines += [f"**{title}**", "", *table(_HEADERS, _rows(rows), "ll")]
        lines += [_ceiling_sentence(block), ""]
    return "\n".join(lines)


def _rows(rows: pd.DataFrame) -> list[list[str]]:
    """One table row per (robot, solver), in the paper's order; an unavailable form says why."""
    out = []
    for r in _in_paper_order(rows).itertuples():
        head = [str(r.robot), str(r.solver)]
        paper_full = paper.TIMES.get(str(r.robot), {}).get(str(r.solver), (float("nan"),))[0]
        if not _available(r.available):
            out.append([*head, f"not available: {r.reason}", *["–"] * 6, ms(paper_full)])
            continue
        sizes = f"{int(r.n_variables)} / {int(r.n_equalities)} / {int(r.n_inequalities)}"
        oracle = min(r.mean_oracle_ms, r.mean_oracle_cold_ms)
        timings = [ms(value / 1e3) for value in (r.mean_full_ms, r.mean_reduced_ms, oracle)]
        speedups = [times(v) for v in (r.speedup_paper_formula, r.speedup_ceiling, r.paper_speedup)]
        out.append([*head, sizes, *timings, *speedups, ms(paper_full)])
    return out


def claims_above_ceiling(rows: pd.DataFrame) -> pd.DataFrame:
    """The measured rows whose paper speedup exceeds the oracle's ceiling, in the paper's order."""
    measured = rows[rows["available"].map(_available)]
    return _in_paper_order(measured[measured["paper_speedup"] > measured["speedup_ceiling"]])


def _ceiling_sentence(block: pd.DataFrame) -> str:
    """Which paper claims no predictor could reach, per form, from the numbers."""
    parts = []
    for form in FORM_TITLES:
        rows = block[(block["form"] == form) & block["available"].map(_available)]
        rows = rows[rows["paper_speedup"].notna()]
        if not len(rows):
            continue
        above = claims_above_ceiling(rows)
        cells = ", ".join(
            f"{r.robot}/{r.solver} (paper {times(r.paper_speedup)}, ceiling "
            f"{times(r.speedup_ceiling)})"
            for r in above.itertuples()
        )
        parts.append(
            f"on the {form} form, {len(above)} of the paper's {len(rows)} speedups exceed the "
            f"oracle's ceiling" + (f": {cells}" if cells else "")
        )
    missing = block[~block["available"].map(_available)]
    unavailable = sorted({f"{r.robot} ({r.form})" for r in missing.itertuples()})
    sentence = "No predictor could reach a claim above the ceiling: " + "; ".join(parts) + "."
    if not parts:
        sentence = "No cell of the paper's figures was measured in this protocol."
    if unavailable:
        sentence += f" Not available, with the reason in the table: {', '.join(unavailable)}."
    return sentence


def _in_paper_order(rows: pd.DataFrame) -> pd.DataFrame:
    """``rows`` sorted by the paper's robot and solver order (others last)."""
    robot_rank = {r: i for i, r in enumerate(ordered(rows["robot"], ROBOTS))}
    solver_rank = {s: i for i, s in enumerate(ordered(rows["solver"], SOLVERS))}
    keys = rows["robot"].astype(str).map(robot_rank) * 1000 + rows["solver"].astype(str).map(
        solver_rank
    )
    return rows.assign(_order=keys).sort_values("_order").drop(columns="_order")


def _available(value: object) -> bool:
    """The ``available`` column as written (bool) or read back (``"True"``)."""
    return str(value).lower() == "true"
