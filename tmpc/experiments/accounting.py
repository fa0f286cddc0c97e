"""``tmpc bench accounting``: the paper's accounting on the condensed and the sparse QP.

The paper's speedup compares solver times only: the backend on the full QP
against the backend on the reduced QP of the predicted rows (t_RMPC, plus t_MPC
when the reduced answer is rejected). The sweep measures it on the condensed QP
(``speedup_tmpc_paper``); the paper's QP is the sparse form (``A y = b,
C y ≤ d``, states and inputs stacked). This benchmark measures both forms side
by side, with the **oracle** beside the trained predictor: the same accounting
with the true active set. ``speedup_ceiling`` is the better of the oracle's two
configurations (the loop's starts, or cold), the ceiling no predictor can pass
in this accounting. How one block is measured:
:mod:`tmpc.experiments.accounting_block`.

``results/accounting.csv`` has one row per (protocol, robot, solver, form),
columns :data:`COLUMNS`:

* ``n_variables``, ``n_equalities``, ``n_inequalities``: the form's QP; ``n``: instances;
* ``mean_<method>_ms``: mean over the instances of each one's median solver time (ms)
  of ``full``, ``reduced``, ``oracle`` and ``oracle_cold``;
* ``speedup_paper_formula = mean_full / mean_reduced``, ``speedup_oracle``,
  ``speedup_oracle_cold`` likewise, ``speedup_ceiling`` the larger oracle speedup:
  ratios of means, as the paper's figures are; ``paper_speedup`` is the paper's
  (:func:`tmpc.paper.paper_speedup`);
* ``alpha``, ``alpha_oracle``: fraction of reduced answers accepted (certified on the
  full QP); ``reduction``: mean fraction of rows the predictor removed;
* ``failures``: (instance, method) pairs without a certified answer (an uncertified
  full solve, or a rejected reduced answer whose full solve failed), never dropped.

A form that cannot be built (:func:`tmpc.robots.sparse_form.sparse_form`) is a
row with ``available`` false and the reason in ``reason``. Each (protocol,
robot, solver) block is stored under ``<out>/accounting_parts`` with the
settings' key, so an interrupted run resumes and a changed setting re-measures.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.errors import ConfigError
from tmpc.experiments.accounting_block import FORMS, METHODS, block_forms, measure_block
from tmpc.experiments.sweep_setup import SweepSettings, block_key
from tmpc.provenance import write_run_info

__all__ = ["COLUMNS", "AccountingSettings", "accounting_table", "run", "run_accounting"]

#: Version of the measurement; stored blocks of another version are re-measured.
VERSION = 1

#: Columns of ``accounting.csv``, in order.
COLUMNS = (
    "protocol", "robot", "solver", "form", "available", "reason", "n_variables",
    "n_equalities", "n_inequalities", "n", "mean_full_ms", "mean_reduced_ms", "mean_oracle_ms",
    "mean_oracle_cold_ms", "speedup_paper_formula", "speedup_oracle", "speedup_oracle_cold",
    "speedup_ceiling", "paper_speedup", "alpha", "alpha_oracle", "reduction", "failures",
)  # fmt: skip


@dataclass(frozen=True)
class AccountingSettings(SweepSettings):
    """Settings of ``tmpc bench accounting`` (the sweep's, with the forms).

    ``max_repair_rounds`` is not used: the paper's formula has no repair round.

    Attributes
    ----------
    n_instances:
        Test-split instances per robot (the first ones; whole episodes in closed loop).
    forms:
        Forms of the QP measured: ``condensed`` (the robot's QP) and ``sparse``
        (states as variables, dynamics as equalities).
    """

    n_instances: int = 100
    forms: tuple[str, ...] = FORMS

    def __post_init__(self) -> None:
        super().__post_init__()
        unknown = [form for form in self.forms if form not in FORMS]
        if unknown or not self.forms:
            raise ConfigError(f"forms must be among {', '.join(FORMS)}, got {list(self.forms)}")

    def key(self) -> str:
        """Hash of everything a stored block depends on (the sweep's key and the version)."""
        text = f"{super().key()}:{VERSION}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_accounting(config: AccountingSettings) -> pd.DataFrame:
    """Every block (resumable); writes ``accounting.csv`` and its run file into ``config.out``."""
    from tmpc.robots.sparse_form import sparse_form

    parts = config.out / "accounting_parts"
    parts.mkdir(parents=True, exist_ok=True)
    forms_cache: dict[str, Any] = {}

    def cached_form(robot: Any) -> Any:  # Atlas's linearisation takes seconds: once per robot
        key = f"{robot.name}:{robot.config!r}"
        if key not in forms_cache:
            forms_cache[key] = sparse_form(robot)
        return forms_cache[key]

    summaries = []
    for protocol in config.protocols:
        for robot in config.robots:
            for solver in config.solvers:
                frame, unavailable = _stored_or_measured(
                    config, parts, (protocol, robot, solver), cached_form
                )
                summaries.append(accounting_table(frame, unavailable, config.forms))
    table = pd.concat(summaries, ignore_index=True)
    table.to_csv(config.out / "accounting.csv", index=False)
    write_run_info(config.out / "accounting_run", config)
    return table


def _stored_or_measured(
    config: AccountingSettings, parts: Path, block: tuple[str, str, str], sparse: Any
) -> tuple[pd.DataFrame, dict[str, str]]:
    """The block's instance rows and unavailable forms: stored under this key, or measured."""
    protocol, robot, solver = block
    path = parts / f"{protocol}__{robot}__{solver}.csv"
    stamp_path = path.with_suffix(".json")
    stamp = json.loads(stamp_path.read_text()) if stamp_path.exists() else {}
    key = block_key(config.key(), config, protocol, robot)
    if path.exists() and stamp.get("key") == key:
        return pd.read_csv(path, keep_default_na=False, na_values=[""]), stamp["unavailable"]
    start = time.perf_counter()
    forms = block_forms(config, robot, solver, protocol, sparse)
    frame = measure_block(forms, config, f"{protocol}/{robot}/{solver}")
    frame.insert(0, "solver", solver)
    frame.insert(0, "robot", robot)
    frame.insert(0, "protocol", protocol)
    sizes = {name: (form.qp.n, form.qp.p, form.qp.m) for name, form in forms.forms.items()}
    for k, column in enumerate(("n_variables", "n_equalities", "n_inequalities")):
        frame[column] = [sizes[name][k] for name in frame["form"]]
    frame["dataset"] = forms.fingerprint
    frame.to_csv(path.with_suffix(".tmp"), index=False)
    path.with_suffix(".tmp").replace(path)
    seconds = time.perf_counter() - start
    stamp = {"key": key, "seconds": seconds, "unavailable": forms.unavailable}
    stamp_path.write_text(json.dumps(stamp))
    if not config.quiet:
        print(f"{protocol}/{robot}/{solver}: measured in {seconds:.1f} s")
    return frame, forms.unavailable


def accounting_table(
    frame: pd.DataFrame, unavailable: dict[str, str], forms: tuple[str, ...] = FORMS
) -> pd.DataFrame:
    """One row per form of a block's instance rows (:data:`COLUMNS`); ``unavailable`` forms
    get a row with the reason. A pure function of its arguments."""
    protocol, robot, solver = (str(frame[c].iloc[0]) for c in ("protocol", "robot", "solver"))
    rows = []
    for form in forms:
        head = {"protocol": protocol, "robot": robot, "solver": solver, "form": form}
        block = frame[frame["form"] == form]
        if form in unavailable or block.empty:
            reason = unavailable.get(form, "not measured")
            rows.append({**head, "available": False, "reason": reason})
            continue
        rows.append({**head, "available": True, "reason": "", **_form_summary(block)})
    reference = paper.TIMES.get(robot, {}).get(solver)
    for row in rows:
        row["paper_speedup"] = paper.paper_speedup(robot, solver) if reference else np.nan
    return pd.DataFrame(rows).reindex(columns=list(COLUMNS))


def _form_summary(block: pd.DataFrame) -> dict[str, Any]:
    """Sizes, mean times (ms), speedups, acceptance, reduction and failures of one form."""
    by_method = {method: rows for method, rows in block.groupby("method")}
    full, reduced, oracle = (by_method[m] for m in ("full", "reduced", "oracle"))
    means = {m: 1e3 * float(by_method[m]["time"].mean()) for m in METHODS}
    m = int(full["n_inequalities"].iloc[0])
    return {
        "n_variables": int(full["n_variables"].iloc[0]),
        "n_equalities": int(full["n_equalities"].iloc[0]),
        "n_inequalities": m,
        "n": len(full),
        "mean_full_ms": means["full"],
        "mean_reduced_ms": means["reduced"],
        "mean_oracle_ms": means["oracle"],
        "mean_oracle_cold_ms": means["oracle_cold"],
        "speedup_paper_formula": means["full"] / means["reduced"],
        "speedup_oracle": means["full"] / means["oracle"],
        "speedup_oracle_cold": means["full"] / means["oracle_cold"],
        "speedup_ceiling": means["full"] / min(means["oracle"], means["oracle_cold"]),
        "alpha": float(_flag(reduced["accepted"]).mean()),
        "alpha_oracle": float(_flag(oracle["accepted"]).mean()),
        "reduction": float(1.0 - (reduced["rows_kept"] / m).mean()) if m else np.nan,
        "failures": int((~_flag(block["certified"])).sum()),
    }


def _flag(column: pd.Series) -> pd.Series:
    """A boolean column as written or as read back from CSV (``True``/``"True"``)."""
    return column.astype(str).str.lower().eq("true")


def format_table(table: pd.DataFrame) -> str:
    """The table as aligned text (times in ms, speedups to two decimals)."""
    shown = table[table["available"].astype(bool)]
    columns = ["protocol", "robot", "solver", "form", "mean_full_ms", "mean_reduced_ms",
               "mean_oracle_ms", "mean_oracle_cold_ms", "speedup_paper_formula",
               "speedup_ceiling", "paper_speedup", "failures"]  # fmt: skip
    text = shown[columns].to_string(index=False, float_format=lambda v: f"{v:.3f}")
    missing = table[~table["available"].astype(bool)]
    notes = [f"{r.protocol}/{r.robot}/{r.solver} {r.form}: not available ({r.reason})"
             for r in missing.itertuples()]  # fmt: skip
    return "\n".join([text, *dict.fromkeys(notes)])


def run(settings: AccountingSettings) -> int:
    """Entry point of ``tmpc bench accounting``."""
    table = run_accounting(settings)
    print(format_table(table))
    failures = int(table["failures"].fillna(0).sum())
    print(f"uncertified answers or errors (counted in the table, never dropped): {failures}")
    return 0
