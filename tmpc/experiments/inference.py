"""``tmpc bench inference``: latency of the deployed predictors, per robot and model.

For every model folder under ``<model_dir>/<robot>/`` (``tmpc train --out``) it
times the **whole** ``predictor.predict(θ)`` call the pipeline makes once per
MPC step — from a NumPy θ to the probabilities and the warm start, checks
included — at batch 1 on one thread (``threadpoolctl`` and
``torch.set_num_threads(1)``): ``calls`` calls after ``warmup`` calls, each
timed with ``time.perf_counter``, on θ cycled through the test split (or
``robot.sample`` when the dataset is absent); and ``predict_batch`` on
``batch`` instances (median of ``repeats``, divided by ``batch``).

Rows (``model`` column): ``transformer`` is what the pipeline loads
(Π^c with Π^w as its warm start), ``transformer[classifier]`` Π^c alone,
``warmstart`` Π^w alone; each with the compiled and the NumPy backend of
:mod:`tmpc.learn.deploy`. With ``--backends`` the candidate runtimes of Π^c
are timed as well (``scope = candidate``): PyTorch eager, TorchScript, ONNX
Runtime (when ``onnx`` is installed to export the graph), NumPy and the
compiled extension — each from raw θ to probabilities.

Writes ``<out>/inference.csv`` and ``<out>/inference.run.json``.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tmpc.errors import DataNotFoundError
from tmpc.experiments.bench_settings import RobotBenchSettings

__all__ = ["COLUMNS", "InferenceSettings", "run", "time_batch", "time_single"]

#: Columns of ``inference.csv``: which predictor, its batch-1 latency, its batched latency.
COLUMNS = (
    "robot", "model", "backend", "scope", "warm_start",
    "batch1_median_us", "batch1_mean_us", "batch1_p10_us", "batch1_p90_us",
    "batch_size", "batch_per_instance_us", "calls", "threads",
)  # fmt: skip


@dataclass(frozen=True)
class InferenceSettings(RobotBenchSettings):
    """Settings of ``tmpc bench inference``.

    Attributes
    ----------
    data_dir:
        Folder with one dataset per robot: θ is cycled through its test split
        (``robot.sample`` when the dataset is absent).
    calls:
        Timed batch-1 calls per predictor (at most 300 for scikit-learn models).
    warmup:
        Untimed calls before them.
    batch:
        Instances per ``predict_batch`` call.
    repeats:
        Timed ``predict_batch`` calls; the median is kept.
    backends:
        Also time the candidate runtimes of Π^c (``scope = candidate``).
    quiet:
        Print only the table.
    """

    data_dir: Path = Path("datasets")
    calls: int = 5000
    warmup: int = 500
    batch: int = 256
    repeats: int = 20
    backends: bool = False
    quiet: bool = False


def time_single(
    predict: Callable[[Any], Any], thetas: np.ndarray, calls: int, warmup: int
) -> np.ndarray:
    """Seconds of each of ``calls`` calls ``predict(θ_i)`` (θ cycled), after ``warmup``."""
    k = thetas.shape[0]
    rows = [np.ascontiguousarray(t) for t in thetas]
    for i in range(warmup):
        predict(rows[i % k])
    times = np.empty(calls)
    clock = time.perf_counter
    for i in range(calls):
        theta = rows[i % k]
        start = clock()
        predict(theta)
        times[i] = clock() - start
    return times


def time_batch(predict_batch: Callable[[Any], Any], thetas: np.ndarray, repeats: int) -> float:
    """Median seconds per instance of ``predict_batch(thetas)`` over ``repeats`` runs."""
    predict_batch(thetas)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        predict_batch(thetas)
        times.append(time.perf_counter() - start)
    return float(np.median(times)) / thetas.shape[0]


def _thetas(robot: str, data: Path, models: Path, count: int) -> np.ndarray:
    from tmpc.datasets.store import load_dataset

    try:
        dataset = load_dataset(data / robot)
        return dataset.theta[dataset.split(0).test][:count]
    except DataNotFoundError:
        from tmpc.learn.checkpoint import read_model_json
        from tmpc.learn.deploy import rebuild_robot

        robot_obj = rebuild_robot(read_model_json(_first_model(models / robot)))
        return np.asarray(robot_obj.sample(count, seed=0))


def _first_model(folder: Path) -> Path:
    for path in sorted(folder.glob("*/model.json")):
        return path.parent
    raise DataNotFoundError(
        f"no trained models in {folder}; run `tmpc train --robot {folder.name} --model all`"
    )


def _predictors(folder: Path) -> list[tuple[str, str, Any]]:
    """``(model, backend, predictor)`` for every model folder of one robot."""
    from tmpc.learn.deploy import compiled_available, load_predictor

    backends = ["compiled", "numpy"] if compiled_available() else ["numpy"]
    found = []
    for model_json in sorted(folder.glob("*/model.json")):
        name = model_json.parent.name
        kind = json.loads(model_json.read_text()).get("kind")
        if kind in ("transformer", "warmstart"):
            for backend in backends:
                found.append((name, backend, load_predictor(model_json.parent, backend=backend)))
                if kind == "transformer":
                    alone = load_predictor(model_json.parent, warm_start=False, backend=backend)
                    found.append((f"{name}[classifier]", backend, alone))
        else:
            found.append((name, "sklearn" if kind == "baseline" else "numpy",
                          load_predictor(model_json.parent)))  # fmt: skip
    return found


def _row(robot: str, model: str, backend: str, scope: str, warm: bool, single: np.ndarray,
         per_instance: float, batch: int) -> dict[str, Any]:  # fmt: skip
    us = single * 1e6
    return {
        "robot": robot,
        "model": model,
        "backend": backend,
        "scope": scope,
        "warm_start": warm,
        "batch1_median_us": float(np.median(us)),
        "batch1_mean_us": float(us.mean()),
        "batch1_p10_us": float(np.quantile(us, 0.1)),
        "batch1_p90_us": float(np.quantile(us, 0.9)),
        "batch_size": batch,
        "batch_per_instance_us": per_instance * 1e6,
        "calls": us.size,
        "threads": 1,
    }


def bench_robot(robot: str, settings: InferenceSettings) -> list[dict[str, Any]]:
    """Rows of every predictor (and, with ``backends``, candidate) of one robot."""
    folder = settings.model_dir / robot
    thetas = _thetas(robot, settings.data_dir, settings.model_dir, max(settings.batch, 256))
    batch = np.ascontiguousarray(np.resize(thetas, (settings.batch, thetas.shape[1])))
    rows = []
    for model, backend, predictor in _predictors(folder):
        heavy = backend == "sklearn"
        calls = min(settings.calls, 300) if heavy else settings.calls
        single = time_single(
            predictor.predict, thetas, calls, min(settings.warmup, 50 if heavy else 10**9)
        )
        per = time_batch(
            predictor.predict_batch, batch, min(settings.repeats, 5) if heavy else settings.repeats
        )
        warm = bool(getattr(predictor, "has_warm_start", False))
        rows.append(_row(robot, model, backend, "predictor", warm, single, per, settings.batch))
        if not settings.quiet:
            print(f"  {robot:9s} {model:24s} {backend:9s} {rows[-1]['batch1_median_us']:9.1f} µs")
    if settings.backends:
        from tmpc.learn.runtimes import candidates

        for name, single_fn, batch_fn in candidates(folder / "transformer"):
            single = time_single(single_fn, thetas, settings.calls, settings.warmup)
            per = time_batch(batch_fn, batch, settings.repeats)
            rows.append(_row(robot, "transformer[classifier]", name, "candidate", False, single,
                             per, settings.batch))  # fmt: skip
            if not settings.quiet:
                print(f"  {robot:9s} candidate {name:14s} {rows[-1]['batch1_median_us']:9.1f} µs")
    return rows


def _print_table(rows: list[dict[str, Any]]) -> None:
    print(f"{'robot':10s} {'model':25s} {'backend':11s} {'scope':9s} "
          f"{'batch-1 median µs':>18s} {'batch-256 µs/inst':>18s}")  # fmt: skip
    for r in rows:
        print(f"{r['robot']:10s} {r['model']:25s} {r['backend']:11s} {r['scope']:9s} "
              f"{r['batch1_median_us']:18.1f} {r['batch_per_instance_us']:18.2f}")  # fmt: skip


def run(settings: InferenceSettings) -> int:
    """Entry point of ``tmpc bench inference``."""
    from threadpoolctl import threadpool_limits

    from tmpc.provenance import run_info

    rows: list[dict[str, Any]] = []
    with threadpool_limits(limits=1):
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass
        for robot in settings.robots:
            rows += bench_robot(robot, settings)
    out = settings.out
    out.mkdir(parents=True, exist_ok=True)
    with (out / "inference.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    info = run_info(settings, command="tmpc bench inference")
    (out / "inference.run.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    _print_table(rows)
    return 0
