"""``results/speedups.csv``: the sweep summarised per (robot, solver), beside the paper.

A pure function of ``results/sweep.csv``. Speedups are ratios of means over
the test instances, as the paper's figures are:

* ``speedup_<method> = mean(full.time) / mean(<method>.time)`` for the
  end-to-end methods (``full_warm``, ``full_hot``, ``tmpc``, ``oracle``, ``kkt``,
  ``kkt_hot``), where
  ``full.time`` includes building the QP for θ, as ``tmpc`` does;
* ``speedup_tmpc_paper = mean(full.t_solve) / mean(tmpc_paper.time)``: the
  paper's accounting, solver time only on both sides (no QP building, no
  inference, no verification).

``alpha`` is the fraction of instances whose first reduced solve was accepted.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from tmpc import paper

__all__ = ["TABLE_HEADINGS", "format_table", "speedup_table"]

END_TO_END = ("full_warm", "full_hot", "tmpc", "oracle", "kkt", "kkt_hot")


def speedup_table(sweep: pd.DataFrame) -> pd.DataFrame:
    """One row per (protocol, robot, solver) with mean/median times, α, speedups and the
    paper's (a sweep without a ``protocol`` column counts as ``iid``)."""
    if "protocol" not in sweep.columns:
        sweep = sweep.assign(protocol="iid")
    rows = []
    keys = ["protocol", "robot", "solver"]
    for (protocol, robot, solver), block in sweep.groupby(keys, sort=False):
        by_method = {method: frame for method, frame in block.groupby("method")}
        full = by_method.get("full")
        if full is None:
            continue
        row: dict[str, object] = {
            "protocol": protocol, "robot": robot, "solver": solver, "n": len(full)
        }  # fmt: skip
        for method, frame in by_method.items():
            row[f"mean_{method}"] = frame["time"].mean()
            row[f"median_{method}"] = frame["time"].median()
            row[f"failures_{method}"] = int((~frame["certified"].astype(bool)).sum())
        row["mean_full_solver_only"] = full["t_solve"].mean()
        for method in END_TO_END:
            if method in by_method:
                row[f"speedup_{method}"] = full["time"].mean() / by_method[method]["time"].mean()
        if "tmpc_paper" in by_method:
            row["speedup_tmpc_paper"] = (
                full["t_solve"].mean() / by_method["tmpc_paper"]["time"].mean()
            )
        tmpc = by_method.get("tmpc")
        if tmpc is not None:
            row["alpha"] = float((tmpc["path"] == "reduced").mean())
            row["reduction"] = float(1.0 - (tmpc["rows_predicted"] / tmpc["m"]).mean())
            row["tmpc_over_oracle"] = (
                by_method["oracle"]["time"].mean() / tmpc["time"].mean()
                if "oracle" in by_method
                else np.nan
            )
        reference = paper.TIMES.get(str(robot), {}).get(str(solver))
        if reference is not None:
            row["paper_mean_full"], row["paper_mean_tmpc"] = reference
            row["paper_speedup"] = reference[0] / reference[1]
        rows.append(row)
    return pd.DataFrame(rows)


#: Column of ``speedups.csv`` → heading of the printed table, in the printed order.
TABLE_HEADINGS = {
    "protocol": "protocol", "robot": "robot", "solver": "solver", "mean_full": "full ms",
    "mean_tmpc": "tmpc ms",
    "mean_oracle": "oracle ms", "alpha": "alpha", "speedup_tmpc_paper": "x paper-formula",
    "paper_speedup": "x paper", "speedup_tmpc": "x end-to-end", "speedup_oracle": "x oracle",
    "speedup_kkt": "x kkt", "speedup_kkt_hot": "x kkt hot",
}  # fmt: skip


def _cell(column: str, value: Any) -> str:
    """A table cell: names as they are, mean times in ms and α to 3 decimals, ratios to 2."""
    if pd.isna(value):
        return "-"
    if column in ("protocol", "robot", "solver"):
        return str(value)
    if column.startswith("mean_"):
        return f"{float(value) * 1e3:.3f}"
    return f"{float(value):.{3 if column == 'alpha' else 2}f}"


def format_table(table: pd.DataFrame) -> str:
    """The speedup table as aligned text (times in ms)."""
    present = [column for column in TABLE_HEADINGS if column in table.columns]
    header = [TABLE_HEADINGS[column] for column in present]
    body = [[_cell(column, record[column]) for column in present] for _, record in table.iterrows()]
    widths = [
        max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(header)
    ]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in body]
    return "\n".join(lines)
