"""The NMPC experiment behind ``tmpc bench nmpc``: data, model, and one row per solve.

Methods (``BenchConfig.methods``), each run on the same scenes:

``full``
    IPOPT on all K obstacles (N·K obstacle rows).
``reach``
    Exact, non-learned removal: only obstacles within the reach radius
    (:meth:`~tmpc.nmpc.problem.NMPCProblem.reachable`), then verify/repair.
``learned``
    The transformer's kept set, then verify/repair/fallback.
``learned+lse``
    The kept set merged per stage by log-sum-exp, CasADi-symbolic (CPU).
``learned+lse-torch``
    The same merge evaluated by the batched PyTorch evaluator through CasADi
    callbacks, once per available device of ``devices`` (``cpu``, ``cuda``).
``lse-all``, ``lse-all-torch``
    No removal, all K obstacles merged per stage (N rows instead of N·K).

Rows are tidy: one per (K, instance, method, device), see :data:`COLUMNS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tmpc.config import progress_bar, to_dict
from tmpc.errors import ConfigError
from tmpc.nmpc.dataset import DatasetConfig, NMPCDataset, generate_dataset, save_dataset
from tmpc.nmpc.model import ModelConfig, TrainedModel, TransformerPredictor, load_model, train_model
from tmpc.nmpc.pipeline import (
    PipelineConfig,
    PipelineResult,
    ReachPredictor,
    RemovalNMPC,
    solve_full,
)
from tmpc.nmpc.problem import NMPCConfig, NMPCProblem, Scene
from tmpc.nmpc.sampling import ScenarioConfig, sample_scenes
from tmpc.nmpc.solve import NMPCSolver

__all__ = ["COLUMNS", "METHODS", "BenchConfig", "prepare_model", "run_experiment"]

METHODS = (
    "full",
    "reach",
    "learned",
    "learned+lse",
    "learned+lse-torch",
    "lse-all",
    "lse-all-torch",
)

#: Timed phases of a solve (``seconds_<phase>`` columns).
COLUMNS_SECONDS = ("total", "predict", "solve", "verify", "fallback")
#: Columns of the results CSV.
COLUMNS = (
    "obstacles",
    "instance",
    "method",
    "device",
    "outcome",
    "success",
    "feasible",
    "kkt",
    "max_violation",
    "stationarity",
    "complementarity",
    "objective",
    "objective_gap",
    "kept",
    "predicted",
    "active",
    "rounds",
    "iterations",
    "seconds_total",
    "seconds_predict",
    "seconds_solve",
    "seconds_verify",
    "seconds_fallback",
)


@dataclass(frozen=True)
class BenchConfig:
    """Everything ``tmpc bench nmpc`` does, from one YAML file.

    Attributes
    ----------
    name:
        Label of the run (names the work folder of dataset and model).
    problem, scenario, dataset, model, pipeline:
        The NMPC, the scene distribution, the training data, the transformer
        and the removal pipeline.
    obstacle_counts:
        Values of K benchmarked.
    instances:
        Test scenes per K (seeded by ``seed`` and K, disjoint from the data seed).
    methods:
        Subset of :data:`METHODS`.
    devices:
        Devices of the ``*-torch`` methods; ``cuda`` is skipped without a GPU.
    seed:
        Seed of the test scenes.
    """

    name: str = "nmpc"
    problem: NMPCConfig = field(default_factory=NMPCConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    obstacle_counts: tuple[int, ...] = (10, 50, 100, 200, 400)
    instances: int = 10
    methods: tuple[str, ...] = METHODS
    devices: tuple[str, ...] = ("cpu", "cuda")
    seed: int = 1000

    def __post_init__(self) -> None:
        unknown = sorted(set(self.methods) - set(METHODS))
        if unknown:
            raise ConfigError(f"unknown NMPC method(s) {unknown}; known: {', '.join(METHODS)}")
        if "full" not in self.methods:
            raise ConfigError("the NMPC benchmark needs the 'full' method (the reference)")
        if self.instances < 1 or not self.obstacle_counts or min(self.obstacle_counts) < 0:
            raise ConfigError("BenchConfig needs instances >= 1 and obstacle counts >= 0")
        if any(d not in ("cpu", "cuda") for d in self.devices):
            raise ConfigError(f"devices must be 'cpu' and/or 'cuda', got {self.devices}")


def prepare_model(
    config: BenchConfig, work: Path, solver: NMPCSolver, retrain: bool = False, quiet: bool = True
) -> tuple[TrainedModel, NMPCDataset | None]:
    """The trained transformer of ``config``: loaded from ``work`` or generated and trained.

    A cached model is reused only when it was trained for the same problem,
    scenario, dataset and model configs (``work/model.pt`` with its
    ``work/config.json``).
    """
    import json

    problem = solver.problem
    key = {
        part: to_dict(getattr(config, part)) for part in ("problem", "scenario", "dataset", "model")
    }
    model_path, key_path = work / "model.pt", work / "config.json"
    cached = not retrain and model_path.exists() and key_path.exists()
    if cached and json.loads(key_path.read_text()) == json.loads(json.dumps(key)):
        return load_model(model_path, problem), None
    dataset = generate_dataset(problem, config.scenario, config.dataset, solver, not quiet)
    save_dataset(dataset, work, key)
    model = train_model(dataset, problem, config.model, not quiet)
    model.save(model_path, problem)
    key_path.write_text(json.dumps(key, indent=2) + "\n")
    return model, dataset


def _methods(
    config: BenchConfig, solver: NMPCSolver, model: TrainedModel
) -> list[tuple[str, str, Any]]:
    """``(method, device, solve(scene) -> PipelineResult)`` for every configured run."""
    import torch

    problem = solver.problem
    learned = TransformerPredictor(model, problem)

    def keep_all(scene: Scene) -> np.ndarray:
        return np.ones(scene.n_obstacles, dtype=bool)

    def pipeline(predictor: Any, merge: str | None, device: str = "cpu") -> Any:
        settings = PipelineConfig(
            config.pipeline.max_repair_rounds, config.pipeline.repair_margin, merge, device
        )
        return RemovalNMPC(solver, predictor, settings).solve

    devices = [d for d in config.devices if d == "cpu" or torch.cuda.is_available()]
    runs: list[tuple[str, str, Any]] = []
    for method in sorted(config.methods, key=lambda m: m != "full"):  # the reference first
        if method == "full":
            runs.append(("full", "cpu", lambda scene: solve_full(solver, scene)))
        elif method == "reach":
            runs.append(("reach", "cpu", pipeline(ReachPredictor(problem), None)))
        elif method == "learned":
            runs.append(("learned", "cpu", pipeline(learned, None)))
        elif method == "learned+lse":
            runs.append(("learned+lse", "cpu", pipeline(learned, "casadi")))
        elif method == "lse-all":
            runs.append(("lse-all", "cpu", pipeline(keep_all, "casadi")))
        else:
            predictor = learned if method.startswith("learned") else keep_all
            runs.extend((method, d, pipeline(predictor, "torch", d)) for d in devices)
    return runs


def _row(
    k: int, i: int, method: str, device: str, result: PipelineResult, active: int
) -> dict[str, Any]:
    c = result.certificate
    return {
        "obstacles": k,
        "instance": i,
        "method": method,
        "device": device,
        "outcome": result.outcome,
        "success": bool(result.success),
        "feasible": bool(c.feasible),
        "kkt": bool(c.kkt),
        "max_violation": c.obstacle_violation,
        "stationarity": c.stationarity,
        "complementarity": c.complementarity,
        "objective": c.objective,
        "objective_gap": np.nan,
        "kept": result.kept,
        "predicted": result.predicted,
        "active": active,
        "rounds": result.rounds,
        "iterations": result.iterations,
        **{f"seconds_{name}": result.seconds.get(name, 0.0) for name in COLUMNS_SECONDS},
    }


def run_experiment(
    config: BenchConfig, model: TrainedModel, solver: NMPCSolver, quiet: bool = True
) -> list[dict[str, Any]]:
    """Solve every test scene with every method; one row each (times in seconds)."""
    problem: NMPCProblem = solver.problem
    runs = _methods(config, solver, model)
    warmup = sample_scenes(
        problem, config.scenario, max(config.obstacle_counts), 1, config.seed - 1
    )
    for _, _, solve in runs:  # first calls: torch/CUDA start-up, model, NLP builds
        solve(warmup[0])
    rows: list[dict[str, Any]] = []
    total = len(config.obstacle_counts) * config.instances
    bar = progress_bar(total=total, quiet=quiet, desc="nmpc bench")
    for k in config.obstacle_counts:
        scenes = sample_scenes(problem, config.scenario, k, config.instances, config.seed + k)
        _prebuild(solver, k, config.methods)
        for i, scene in enumerate(scenes):
            reference: float | None = None
            active = 0
            for method, device, solve in runs:
                result = solve(scene)
                row = _row(k, i, method, device, result, active)
                if method == "full":
                    ok = result.outcome == "full"
                    reference = result.certificate.objective if ok else None
                    g = problem.obstacle_values(result.solution.z, scene)
                    active = int(np.sum(g.max(axis=0, initial=-np.inf) >= -1e-6)) if ok else -1
                    row["active"] = active
                if reference is not None and result.success:
                    gap = (result.certificate.objective - reference) / max(abs(reference), 1.0)
                    row["objective_gap"] = gap
                rows.append(row)
            bar.update()
    bar.close()
    return rows


def _prebuild(solver: NMPCSolver, k: int, methods: tuple[str, ...]) -> None:
    """Build the NLPs a K-obstacle scene can need, so that no timing includes a build."""
    if k == 0:
        solver.nlp("plain", 0)
        return
    solver.nlp("plain", k)
    capacity = solver.capacity(1)
    while capacity < min(2 * k, 128):
        solver.nlp("plain", capacity)
        if any(m == "learned+lse" for m in methods):
            solver.nlp("lse", capacity)
        capacity *= 2
    if "lse-all" in methods:
        solver.nlp("lse", solver.capacity(k))
