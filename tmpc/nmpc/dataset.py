"""Datasets of solved obstacle NMPCs: scenes θ and which obstacles are active.

Each instance draws K from ``obstacle_counts`` and a scene from
:func:`tmpc.nmpc.sampling.sample_scene`, then solves the NMPC on the obstacles
a feasible trajectory can reach (:meth:`~tmpc.nmpc.problem.NMPCProblem.reachable`;
the others can never be active, so the NLP has the same feasible set and
optima and the labels of the unreachable ones are 0 by construction). Only
answers whose certificate against **all** K obstacles is KKT are kept. The
label of obstacle j is *active at the optimum*: ``max_k g_{k,j} >= -active``
(``Tolerances.active`` of the problem's profile, m²).

Instances are grouped by K, so a training batch needs no padding. The ragged
arrays are stored in one ``.npz`` (obstacles concatenated, ``offsets`` per
instance) with ``run.json`` beside it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tmpc.config import progress_bar, to_dict
from tmpc.errors import ConfigError, DataNotFoundError
from tmpc.nmpc.problem import NMPCProblem, Scene
from tmpc.nmpc.sampling import ScenarioConfig, sample_scene
from tmpc.nmpc.solve import NMPCSolver
from tmpc.nmpc.verify import certify_nmpc
from tmpc.qp.certificate import PROFILES

__all__ = ["DatasetConfig", "NMPCDataset", "generate_dataset", "load_dataset", "save_dataset"]


@dataclass(frozen=True)
class DatasetConfig:
    """What :func:`generate_dataset` draws.

    Attributes
    ----------
    instances:
        Number of scenes drawn (uncertified ones are dropped).
    obstacle_counts:
        The values of K, drawn uniformly per instance.
    seed:
        Seed of the draw.
    """

    instances: int = 400
    obstacle_counts: tuple[int, ...] = (10, 25, 50, 100)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.instances < 1 or not self.obstacle_counts or min(self.obstacle_counts) < 1:
            raise ConfigError("DatasetConfig needs instances >= 1 and obstacle counts >= 1")


@dataclass(frozen=True, eq=False)
class NMPCDataset:
    """Solved scenes with their active-obstacle labels.

    Attributes
    ----------
    scenes:
        The scenes θ.
    active:
        Per scene, ``(K,)`` booleans: obstacle active at the optimum.
    objectives:
        ``(n,)`` optimal costs.
    dropped:
        Number of drawn scenes whose answer did not certify.
    """

    scenes: list[Scene]
    active: list[NDArray[np.bool_]]
    objectives: NDArray[np.float64]
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.scenes)

    def summary(self) -> dict[str, float]:
        """Mean K, mean number of active obstacles and the fraction active."""
        counts = np.array([s.n_obstacles for s in self.scenes], dtype=float)
        active = np.array([a.sum() for a in self.active], dtype=float)
        return {
            "instances": float(len(self)),
            "dropped": float(self.dropped),
            "mean_obstacles": float(counts.mean()),
            "mean_active": float(active.mean()),
            "active_fraction": float(active.sum() / max(counts.sum(), 1.0)),
        }


def generate_dataset(
    problem: NMPCProblem,
    scenario: ScenarioConfig,
    config: DatasetConfig,
    solver: NMPCSolver | None = None,
    progress: bool = False,
) -> NMPCDataset:
    """Draw, solve and certify ``config.instances`` scenes (see the module docstring)."""
    solver = solver or NMPCSolver(problem)
    rng = np.random.default_rng(config.seed)
    counts = rng.choice(np.asarray(config.obstacle_counts), size=config.instances)
    seeds = rng.integers(0, 2**31 - 1, size=config.instances)
    threshold = PROFILES[problem.config.tolerances].active
    scenes, labels, objectives, dropped = [], [], [], 0
    for k, seed in progress_bar(
        list(zip(counts, seeds, strict=True)), quiet=not progress, desc="nmpc data"
    ):
        scene = sample_scene(problem, scenario, int(k), int(seed))
        solution = solver.solve(scene, keep=problem.reachable(scene))
        certificate = certify_nmpc(problem, scene, solution)
        if not (solution.converged and certificate.kkt):
            dropped += 1
            continue
        g = problem.obstacle_values(solution.z, scene)
        scenes.append(scene)
        labels.append(np.asarray(g.max(axis=0) >= -threshold))
        objectives.append(solution.objective)
    order = np.argsort([s.n_obstacles for s in scenes], kind="stable")
    return NMPCDataset(
        [scenes[i] for i in order],
        [labels[i] for i in order],
        np.asarray(objectives, dtype=float)[order],
        dropped,
    )


def save_dataset(dataset: NMPCDataset, folder: Path | str, config: object = None) -> Path:
    """Write ``folder/nmpc_dataset.npz`` and ``run.json``; returns the npz path."""
    from tmpc.provenance import write_run_info

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sizes = np.array([s.n_obstacles for s in dataset.scenes], dtype=np.int64)
    path = folder / "nmpc_dataset.npz"
    np.savez_compressed(
        path,
        offsets=np.concatenate([[0], np.cumsum(sizes)]),
        initial_states=np.array([s.initial_state for s in dataset.scenes]).reshape(-1, 4),
        goals=np.array([s.goal for s in dataset.scenes]).reshape(-1, 2),
        centres=np.concatenate([s.centres for s in dataset.scenes] + [np.zeros((0, 2))]),
        radii=np.concatenate([s.radii for s in dataset.scenes] + [np.zeros(0)]),
        active=np.concatenate([*dataset.active, np.zeros(0, dtype=bool)]),
        objectives=dataset.objectives,
        dropped=np.array(dataset.dropped),
    )
    summary = json.loads(json.dumps(dataset.summary()))
    write_run_info(folder, to_dict(config) if config is not None else None, dataset=summary)
    return path


def load_dataset(path: Path | str) -> NMPCDataset:
    """Read a dataset written by :func:`save_dataset`."""
    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"NMPC dataset {path} not found; run `tmpc bench nmpc` to make one")
    data = np.load(path)
    offsets = data["offsets"]
    scenes, active = [], []
    for i in range(offsets.size - 1):
        part = slice(int(offsets[i]), int(offsets[i + 1]))
        scenes.append(
            Scene(
                data["initial_states"][i],
                data["goals"][i],
                data["centres"][part],
                data["radii"][part],
            )
        )
        active.append(data["active"][part].astype(bool))
    return NMPCDataset(scenes, active, data["objectives"], int(data["dropped"]))
