"""``tmpc bench sweep``: every robot × every solver, full QP vs TransformerMPC.

For each robot and solver, every test instance is timed with every method
(:mod:`tmpc.experiments.sweep_timing`, where the methods and the timing
protocol are described) on the instances and controllers of
:mod:`tmpc.experiments.sweep_setup`, which also holds the settings
(:class:`~tmpc.experiments.sweep_setup.SweepSettings`).

Rows of ``results/sweep.csv`` are keyed by (robot, instance, solver, method)
and carry every timing component, rows kept, path, certificate residuals,
``|z − z*|`` and the objective gap. A failure is a row with its reason, never
dropped. Each (robot, solver) block is stored under ``<out>/sweep_parts`` as
soon as it is done, with its key beside it (the settings, the models and the
dataset: :func:`~tmpc.experiments.sweep_setup.block_key`), so an interrupted sweep
resumes where it stopped and a changed setting re-measures. The speedups
(``speedups.csv``, :mod:`tmpc.experiments.speedups`) are computed from the
whole ``sweep.csv``.
"""

from __future__ import annotations

import json
import time

import pandas as pd

from tmpc.experiments.sweep_setup import SweepSettings, block_key
from tmpc.experiments.sweep_timing import METHODS, PIPELINE_METHODS, PLAIN_METHODS, run_block
from tmpc.provenance import write_run_info

__all__ = [
    "METHODS",
    "PIPELINE_METHODS",
    "PLAIN_METHODS",
    "SweepSettings",
    "run",
    "run_sweep",
]


def run_sweep(config: SweepSettings) -> pd.DataFrame:
    """The whole sweep, resumable; writes ``sweep.csv`` and ``speedups.csv`` into ``config.out``."""
    from tmpc.experiments.speedups import speedup_table

    out = config.out
    parts = out / "sweep_parts"
    parts.mkdir(parents=True, exist_ok=True)
    settings_key = config.key()
    frames = []
    blocks = [(p, r, s) for p in config.protocols for r in config.robots for s in config.solvers]
    for protocol, robot, solver in blocks:
        path = parts / f"{protocol}__{robot}__{solver}.csv"
        stamp = path.with_suffix(".json")
        key = block_key(settings_key, config, protocol, robot)
        if path.exists() and stamp.exists() and json.loads(stamp.read_text()).get("key") == key:
            frames.append(pd.read_csv(path))
            continue
        start = time.perf_counter()
        frame = run_block(config, robot, solver, protocol)
        frame.to_csv(path.with_suffix(".tmp"), index=False)
        path.with_suffix(".tmp").replace(path)
        stamp.write_text(json.dumps({"key": key, "seconds": time.perf_counter() - start}))
        frames.append(frame)
        if not config.quiet:
            print(_block_summary(frame))
    sweep = pd.concat(frames, ignore_index=True)
    sweep.to_csv(out / "sweep.csv", index=False)
    table = speedup_table(sweep)
    table.to_csv(out / "speedups.csv", index=False)
    write_run_info(out / "sweep_run", config)
    return sweep


def _block_summary(frame: pd.DataFrame) -> str:
    means = frame.groupby("method")["time"].mean()
    full = means.get("full", float("nan"))
    parts = [f"{m}={means[m] * 1e3:.3f}ms ({full / means[m]:.2f}x)" for m in METHODS if m in means]
    uncertified = int((~frame["certified"].astype(bool)).sum())
    return (
        f"{frame['robot'].iloc[0]}/{frame['solver'].iloc[0]}: "
        + ", ".join(parts)
        + (f"; {uncertified} uncertified rows" if uncertified else "")
    )


def run(settings: SweepSettings) -> int:
    """Entry point of ``tmpc bench sweep``."""
    from tmpc.experiments.speedups import format_table

    sweep = run_sweep(settings)
    print(format_table(pd.read_csv(settings.out / "speedups.csv")))
    uncertified = ~sweep["certified"].astype(bool)
    accelerated = int((uncertified & sweep["method"].isin(PIPELINE_METHODS)).sum())
    plain = int((uncertified & sweep["method"].isin(PLAIN_METHODS)).sum())
    print(
        f"uncertified answers of TransformerMPC ({', '.join(PIPELINE_METHODS)}): {accelerated}; "
        f"failures of the plain solvers ({', '.join(PLAIN_METHODS)}): {plain}"
    )
    return 0
