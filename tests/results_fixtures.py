"""Small synthetic results folders, shaped like the real ones, for the figure and report tests.

:func:`write_results` writes every input of ``tmpc figures`` / ``tmpc report``
into a folder: a sweep frame with the columns of :mod:`tmpc.experiments.sweep`
(summarised by the real :func:`tmpc.experiments.speedups.speedup_table`), a
closed-loop frame as :mod:`tmpc.experiments.closed_loop` writes it, ``accuracy.csv``
through :func:`tmpc.learn.metrics.write_accuracy_csv`, a small ``nmpc.csv``
with :data:`tmpc.nmpc.experiment.COLUMNS`, inference and solver tables,
``run.json`` files and minimal dataset cards. The numbers are made up but
exact, so tests can check that they come back in the outputs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

ROBOTS = ("upkie", "crazyflie", "atlas")
SOLVERS = ("cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases")
ROWS = {"upkie": 100, "crazyflie": 320, "atlas": 116}
MODELS = ("transformer", "mlp", "rf", "gb", "svm", "lr", "all_inactive", "most_frequent")
#: Full-solve mean seconds of each solver (the same on every robot, times a robot factor).
BASE = {"cvxopt": 4e-3, "daqp": 1e-4, "ecos": 2e-3, "highs": 1e-3, "piqp": 3e-4,
        "proxqp": 2e-4, "qpoases": 5e-4}  # fmt: skip
FACTOR = {"upkie": 1.0, "crazyflie": 2.0, "atlas": 1.5}


def sweep_frame(instances: int = 6, seed: int = 0) -> pd.DataFrame:
    """A sweep with every method; the last instance of each block takes the full fallback."""
    rng = np.random.default_rng(seed)
    rows = []
    for robot in ROBOTS:
        m = ROWS[robot]
        for solver in SOLVERS:
            base = BASE[solver] * FACTOR[robot]
            for i in range(instances):
                rows.extend(_instance(robot, solver, i, base, m, i == instances - 1, rng))
    frame = pd.DataFrame(rows)
    frame["n"] = 40
    frame["dataset"] = "0123456789abcdef"
    return frame


def _instance(robot, solver, i, base, m, miss, rng):
    jitter = 1.0 + 0.01 * rng.standard_normal()
    common = {"robot": robot, "solver": solver, "instance": i, "m": m, "certified": True}
    full = {
        **common,
        "method": "full",
        "time": base * jitter,
        "t_solve": 0.8 * base * jitter,
        "t_build": 0.2 * base * jitter,
        "path": "full",
        "warm_start_used": False,
        "status": "optimal",
        "dz": 1e-9,
        "objective_gap": 1e-12,
    }
    warm = {**full, "method": "full_warm", "warm_start_used": solver in ("cvxopt", "daqp")}
    stages = {
        "t_inference": 2e-5,
        "t_build": 1e-5,
        "t_solve": 0.2 * base,
        "t_verify": 1e-5,
        "t_repair": 0.0,
        "t_full": base if miss else 0.0,
    }
    tmpc = {
        **common,
        "method": "tmpc",
        **stages,
        "time": sum(stages.values()),
        "t_reduced_adapter": 0.18 * base,
        "path": "full" if miss else "reduced",
        "rows_kept": m if miss else 9,
        "rows_predicted": 9,
        "rounds": 0,
        "status": "optimal",
        "dz": 2e-9,
        "objective_gap": 1e-12,
    }
    oracle = {
        **tmpc,
        "method": "oracle",
        "t_full": 0.0,
        "path": "reduced",
        "rows_kept": 8,
        "time": tmpc["time"] - stages["t_full"],
    }
    kkt = {**oracle, "method": "kkt", "path": "analytic", "time": 0.8 * oracle["time"]}
    kkt_hot = {**kkt, "method": "kkt_hot", "time": 0.7 * oracle["time"]}
    paper = {
        **common,
        "method": "tmpc_paper",
        "path": tmpc["path"],
        "rows_kept": tmpc["rows_kept"],
        "status": "optimal",
        "t_solve": tmpc["t_reduced_adapter"],
        "t_full": full["t_solve"] if miss else 0.0,
        "time": tmpc["t_reduced_adapter"] + (full["t_solve"] if miss else 0.0),
    }
    hot = [kkt_hot] if solver in ("daqp", "qpoases") else []  # backends with a workspace
    return [full, warm, tmpc, paper, oracle, kkt, *hot]


def closed_loop_frame(steps: int = 12) -> pd.DataFrame:
    """Two episodes per robot, both controllers, a gap of 1e-9 between them."""
    frames = []
    for robot in ROBOTS:
        for episode in range(2):
            for controller in ("full", "tmpc"):
                t = np.arange(steps) * 0.05
                frame = pd.DataFrame(
                    {
                        "robot": robot,
                        "episode": episode,
                        "controller": controller,
                        "step": np.arange(steps),
                        "time": t,
                        "solve_time": (2e-4 if controller == "full" else 1e-4) * np.ones(steps),
                        "path": ["reduced"] * (steps - 1) + ["repaired"],
                    }
                )
                offset = 1e-9 if controller == "tmpc" else 0.0
                for j in range(3):
                    frame[f"state_{j}"] = np.exp(-t * (j + 1)) * (episode + 1) + offset
                frame["input_0"] = -frame["state_0"]
                frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def accuracy_rows() -> list[dict]:
    """One row per robot × model × threshold kind, exact accuracy 0.01·(index+1)·(kind+1)."""
    rows = []
    for r, robot in enumerate(ROBOTS):
        for k, model in enumerate(MODELS):
            for j, kind in enumerate(("0.5", "coverage")):
                rows.append(
                    {
                        "robot": robot,
                        "model": model,
                        "threshold_kind": kind,
                        "threshold": 0.5 if kind == "0.5" else 0.1,
                        "split": "test",
                        "instances": 200,
                        "rows": ROWS[robot],
                        "exact_accuracy": round(0.9 - 0.1 * k + 0.02 * r - 0.05 * j, 4),
                        "row_accuracy": 0.99,
                        "precision": 0.8,
                        "recall": 0.9,
                        "f1": 0.85,
                        "coverage": round(0.95 + 0.04 * j - 0.01 * k, 4),
                        "reduction": round(0.9 - 0.02 * j, 4),
                        "mean_predicted_active": 9.0,
                        "mean_true_active": 8.0,
                        "dataset_fingerprint": "0123456789abcdef",
                    }
                )
    return rows


def nmpc_frame() -> pd.DataFrame:
    """Three K values, two scenes, the methods full / learned / learned+lse."""
    from tmpc.nmpc.experiment import COLUMNS

    rows = []
    for k in (10, 50, 100):
        for instance in range(2):
            for method, seconds in (("full", 1e-3 * k), ("learned", 5e-3), ("learned+lse", 6e-3)):
                row = dict.fromkeys(COLUMNS, 0.0)
                row.update(
                    obstacles=k,
                    instance=instance,
                    method=method,
                    device="cpu",
                    outcome="full" if method == "full" else "reduced",
                    success=True,
                    feasible=True,
                    kkt=method != "learned+lse",
                    max_violation=1e-9,
                    objective_gap=0.0,
                    kept=4 if method != "full" else k,
                    predicted=4,
                    active=2,
                    rounds=0,
                    seconds_total=seconds,
                )
                rows.append(row)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def inference_frame() -> pd.DataFrame:
    """``inference.csv``: the transformer per robot, 20 µs at batch 1."""
    from tmpc.experiments.inference import COLUMNS

    rows = [
        dict.fromkeys(COLUMNS, 1)
        | {"robot": r, "model": "transformer", "backend": "compiled", "scope": "pipeline",
           "warm_start": True, "batch1_median_us": 20.0, "batch_per_instance_us": 2.0}
        for r in ROBOTS
    ]  # fmt: skip
    return pd.DataFrame(rows, columns=list(COLUMNS))


def solvers_frame() -> pd.DataFrame:
    """``solvers.csv``: three problems, two repeats; ECOS fails on P0 (a known exception)."""
    from tmpc.experiments.conformance import COLUMNS

    rows = []
    for solver in SOLVERS:
        for i in range(3):
            for repeat in range(2):
                ok = i != 0 or solver != "ecos"
                rows.append(
                    dict.fromkeys(COLUMNS, 0.0)
                    | {"problem": f"P{i}", "family": "P", "solver": solver, "repeat": repeat,
                       "status": "optimal" if ok else "uncertified", "certified": ok,
                       "expected_failure": not ok, "solve_time": 1e-4, "setup_time": 1e-5,
                       "iterations": 5, "raw_status": ""}
                )  # fmt: skip
    return pd.DataFrame(rows, columns=list(COLUMNS))


def card(robot: str) -> dict:
    """The parts of a dataset card the report reads."""
    return {
        "robot": robot,
        "fingerprint": "0123456789abcdef",
        "instances": {"requested": 1000, "stored": 1000, "failed": 0},
        "problem": {"n_params": 5, "n_variables": 40, "n_rows": ROWS[robot], "n_equalities": 0},
        "active_sets": {
            "fraction_empty": 0.3,
            "mean_active": 8.0,
            "fraction_rows_inactive": 0.92,
            "distinct_active_sets": 300,
            "max_active": 30,
        },
    }


def step_frame() -> pd.DataFrame:
    """``step.csv`` of ``tmpc bench step``: every robot × stream × segment × method."""
    methods = ("daqp_lean_hot", "daqp_lean_cold", "daqp_hot", "qpoases_hot", "tinympc",
               "tmpc_step", "tmpc_step_transformer_only")  # fmt: skip
    streams = [("closed_loop", "all"), ("closed_loop", "hard"), ("iid", "all"),
               ("closed_loop_switch", "all"),
               ("closed_loop_switch", "switch"), ("closed_loop_switch", "track")]  # fmt: skip
    rows = []
    for r, robot in enumerate(ROBOTS):
        for protocol, segment in streams:
            if protocol == "closed_loop_switch" and robot == "atlas":
                continue  # no reference in θ
            for k, method in enumerate(methods):
                if method == "tinympc" and robot != "crazyflie":
                    continue
                tmpc = method.startswith("tmpc")
                median = (4.0 if method == "tmpc_step" else 20.0 + 10 * k) * (1 + r)
                rows.append({
                    "robot": robot, "protocol": protocol, "segment": segment, "method": method,
                    "n": 500, "calls": 1500, "median_us": median, "p99_us": 3 * median,
                    "mean_us": 1.2 * median, "certified": 0.0 if method == "tinympc" else 1.0,
                    "max_dz": 0.1 if method == "tinympc" else 1e-12,
                    "median_iterations": np.nan if tmpc else 3.0,
                    "share_previous": (0.95 if method == "tmpc_step" else 0.0) if tmpc else np.nan,
                    "share_predicted": (0.04 if method == "tmpc_step" else 0.9) if tmpc else np.nan,
                    "share_fallback": (0.01 if method == "tmpc_step" else 0.1) if tmpc else np.nan,
                })  # fmt: skip
    return pd.DataFrame(rows)


def write_results(folder: Path, data: Path | None = None) -> Path:
    """Every input of the figures and the report into ``folder`` (cards into ``data``)."""
    from tmpc.experiments.speedups import speedup_table
    from tmpc.learn.metrics import write_accuracy_csv
    from tmpc.provenance import write_run_info

    folder.mkdir(parents=True, exist_ok=True)
    sweep = sweep_frame()
    sweep.to_csv(folder / "sweep.csv", index=False)
    speedup_table(sweep).to_csv(folder / "speedups.csv", index=False)
    closed_loop_frame().to_csv(folder / "closed_loop.csv", index=False)
    write_accuracy_csv(accuracy_rows(), folder / "accuracy.csv")
    nmpc_frame().to_csv(folder / "nmpc.csv", index=False)
    inference_frame().to_csv(folder / "inference.csv", index=False)
    solvers_frame().to_csv(folder / "solvers.csv", index=False)
    step_frame().to_csv(folder / "step.csv", index=False)
    for run in ("sweep_run", "closed_loop_run", "nmpc_run"):
        write_run_info(folder / run, {"fixture": True})
    (folder / "reproduce_time.json").write_text(json.dumps({"seconds": 1234.5, "mode": "full"}))
    if data is not None:
        for robot in ROBOTS:
            (data / robot).mkdir(parents=True, exist_ok=True)
            (data / robot / "card.json").write_text(json.dumps(card(robot)))
    return folder
