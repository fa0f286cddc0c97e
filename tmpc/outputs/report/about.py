"""Report: the robots, the machine and provenance, limitations.

The robots' sizes are read from the robot registry (:func:`tmpc.robots.load`
with default configs) and the dataset cards of each protocol; the machine,
versions, dates and commits from the ``run.json`` files (:mod:`tmpc.provenance`);
the wall time of ``./reproduce.sh`` from ``results/reproduce_time.json``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tmpc import paper
from tmpc.errors import TmpcError
from tmpc.outputs.report.context import ReportContext, number, pct, table
from tmpc.outputs.schemas import ROBOTS

__all__ = ["limitations_section", "provenance_section", "robots_section"]

#: run.json folders of the results, in the order they are listed.
RUN_FOLDERS = ("sweep_run", "closed_loop_run", "nmpc_run", "solvers_run")


def _robot_row(name: str) -> list[str]:
    states, inputs = paper.ROBOT_DIMENSIONS.get(name, (np.nan, np.nan))
    try:
        from tmpc.robots import load

        robot = load(name)
        ours = f"{robot.nx} / {robot.nu}"  # type: ignore[attr-defined]
        horizon = str(getattr(robot, "horizon", "–"))
    except (TmpcError, AttributeError):
        ours, horizon = "–", "–"
    return [name, f"{states} / {inputs}", ours, horizon]


def _dataset_row(ctx: ReportContext, protocol: str, name: str, card: dict[str, Any]) -> list[str]:
    problem, stats = card.get("problem", {}), card.get("active_sets", {})
    generation = card.get("config", {}).get("generation", {})
    steps = generation.get("episode_steps", "–") if protocol == "closed_loop" else "–"
    return [
        ctx.name(protocol), name,
        f"{problem.get('n_variables', '–')}, {problem.get('n_rows', '–')}, "
        f"{problem.get('n_params', '–')}",
        str(card.get("instances", {}).get("stored", "–")), str(steps),
        number(stats.get("mean_active")), pct(stats.get("fraction_empty")),
        str(stats.get("distinct_active_sets", "–")),
    ]  # fmt: skip


def robots_section(ctx: ReportContext) -> list[str]:
    """Section 6: the three MPC problems, ours beside the paper's statement, and each
    protocol's datasets."""
    datasets = [
        _dataset_row(ctx, protocol, name, card)
        for protocol in ctx.protocols() or [ctx.headline]
        for name, card in ctx.cards_of(protocol).items()
    ]
    upkie = ctx.cards.get("upkie", {}).get("problem", {})
    return [
        "## 6. The robots",
        "",
        *table(["robot", "paper: states / inputs", "ours: states / inputs", "horizon"],
               [_robot_row(name) for name in ROBOTS], "l"),
        "The datasets of each protocol (dataset cards; closed loop: steps per episode; the "
        "share of empty active sets grows with it, since longer episodes spend more steps near "
        "the target, where no constraint is active):",
        "",
        *table(["protocol", "robot", "QP n, m, d", "instances", "steps per episode",
                "mean active rows", "empty active set", "distinct active sets"],
               datasets, "ll"),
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
    for protocol in ctx.protocols() or [ctx.headline]:
        for robot, card in ctx.cards_of(protocol).items():
            if isinstance(card.get("provenance"), dict):
                runs.append((f"dataset {protocol}/{robot}", card["provenance"]))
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
        "The paper describes closed-loop tasks but not how long its episodes are nor where "
        "they start; tmpc's closed-loop protocol runs episodes of a fixed number of steps "
        "(section 6) from each robot's initial-state box, and the share of empty active sets, "
        "hence what an exact accuracy means, depends on that length.",
        "Linear-MPC inference and solves run on the CPU; the GPU is only used, when present, "
        "in the NMPC benchmark.",
    ]
    if n is not None:
        items.insert(
            1, f"At least {n} test problems per protocol × robot × solver cell (the paper: 500)."
        )
    return ["## 8. Limitations", "", *(f"- {item}" for item in items), ""]
