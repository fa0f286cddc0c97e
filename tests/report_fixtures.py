"""A results folder with both protocols, for the report tests.

:func:`write_protocol_results` starts from :func:`results_fixtures.write_results`
(every CSV, run file and the closed-loop, NMPC, inference and solver tables)
and rewrites what is per protocol: ``sweep.csv`` and ``speedups.csv`` with the
``closed_loop`` rows (the fixture's numbers) and the ``iid`` rows (every time
×1.5, every speedup the same), ``accuracy.csv`` with the columns of
:data:`tmpc.learn.metrics.ACCURACY_COLUMNS` for both protocols (``iid`` exact
accuracies 0.3 lower; ``previous_shifted`` on closed loop only), the dataset
cards under ``<data>/<protocol>/<robot>`` and a ``step.csv``. The numbers are
made up but exact.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
from results_fixtures import ROBOTS, accuracy_rows, card, sweep_frame, write_results

PROTOCOLS = ("closed_loop", "iid")
#: An absolute POSIX or Windows path inside text: a slash-led name followed by another slash.
ABSOLUTE = re.compile(r"(?:^|[\s`(\[\"'=:])(/[\w.-]+/[\w./-]*|[A-Za-z]:\\[\w\\.-]+)")


def section(text: str, heading: str) -> str:
    """From ``heading`` to the next heading of the same or a higher level."""
    start = text.index(heading)
    level = heading.split(" ")[0]
    ends = [text.find(f"\n{'#' * k} ", start + 1) for k in range(2, len(level) + 1)]
    ends = [e for e in ends if e > 0]
    return text[start : min(ends) if ends else None]


def table_row(text: str, first_cells: str) -> list[str]:
    """The cells of the Markdown table row starting with ``first_cells`` (``a | b``)."""
    for line in text.splitlines():
        if line.startswith(f"| {first_cells} |"):
            return [cell.strip() for cell in line.strip("|").split("|")]
    raise AssertionError(f"no table row {first_cells!r}")


def absolute_paths(text: str) -> list[str]:
    """The absolute paths written in ``text`` (committed files must have none)."""
    return ABSOLUTE.findall(text)


#: Exact accuracy subtracted on the i.i.d. protocol.
IID_DROP = 0.3
#: Closed-loop share of empty active sets per robot (the i.i.d. cards: 0.1).
EMPTY = {"upkie": 0.84, "crazyflie": 0.865, "atlas": 0.66}
#: step.csv: (method, median µs, p99 µs) per robot and protocol.
STEP_METHODS = (("tmpc_step", 10.0, 30.0), ("daqp_lean_hot", 25.0, 45.0), ("daqp_cold", 60.0, 90.0))


def protocol_sweep() -> pd.DataFrame:
    """The fixture sweep once per protocol, ``iid`` times ×1.5."""
    base = sweep_frame().drop(columns=["protocol"], errors="ignore")
    iid = base.copy()
    for column in [c for c in iid.columns if c == "time" or c.startswith("t_")]:
        iid[column] = 1.5 * iid[column]
    frames = [frame.assign(protocol=p) for p, frame in zip(PROTOCOLS, (base, iid), strict=True)]
    sweep = pd.concat(frames, ignore_index=True)
    return sweep[["protocol", *base.columns]]


def protocol_accuracy_rows() -> list[dict]:
    """The fixture's accuracy rows per protocol with the subset columns filled in."""
    rows = []
    for protocol in PROTOCOLS:
        for row in accuracy_rows():
            if row["model"] == "all_inactive" and protocol == "closed_loop":
                row = {**row, "exact_accuracy": EMPTY[row["robot"]]}
            drop = IID_DROP if protocol == "iid" else 0.0
            rows.append(
                {**row, "protocol": protocol,
                 "exact_accuracy": round(row["exact_accuracy"] - drop, 4),
                 "exact_accuracy_nonempty": round(row["exact_accuracy"] / 4, 4),
                 "exact_accuracy_unseen": round(row["exact_accuracy"] / 8, 4),
                 "share_nonempty": round(1 - EMPTY[row["robot"]], 4) if not drop else 0.9,
                 "share_unseen": 0.05}
            )  # fmt: skip
            if protocol == "closed_loop" and row["model"] == "most_frequent":
                rows.append({**rows[-1], "model": "previous_shifted", "exact_accuracy": 0.5})
    return rows


def step_frame() -> pd.DataFrame:
    """``step.csv``: three methods per robot and protocol."""
    rows = [
        {"robot": robot, "protocol": protocol, "method": method, "n": 100,
         "median_us": median * (1.5 if protocol == "iid" else 1.0), "p99_us": p99,
         "certified": True, "max_dz": 1e-10}
        for protocol in PROTOCOLS for robot in ROBOTS for method, median, p99 in STEP_METHODS
    ]  # fmt: skip
    return pd.DataFrame(rows)


def write_protocol_results(folder: Path, data: Path, step: bool = True) -> Path:
    """Every input of the report, both protocols, into ``folder`` (cards into ``data``)."""
    from tmpc.experiments.speedups import speedup_table
    from tmpc.learn.metrics import write_accuracy_csv

    write_results(folder)
    sweep = protocol_sweep()
    sweep.to_csv(folder / "sweep.csv", index=False)
    speedup_table(sweep).to_csv(folder / "speedups.csv", index=False)
    (folder / "accuracy.csv").unlink()
    write_accuracy_csv(protocol_accuracy_rows(), folder / "accuracy.csv")
    if step:
        step_frame().to_csv(folder / "step.csv", index=False)
    for protocol in PROTOCOLS:
        for robot in ROBOTS:
            content = card(robot)
            content["active_sets"]["fraction_empty"] = (
                EMPTY[robot] if protocol == "closed_loop" else 0.1
            )
            content["config"] = {"generation": {"episode_steps": 50, "sampler": protocol}}
            (data / protocol / robot).mkdir(parents=True, exist_ok=True)
            (data / protocol / robot / "card.json").write_text(json.dumps(content))
    return folder
