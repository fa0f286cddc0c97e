"""Datasets of certified MPC solutions: sample θ, solve, certify, store in chunks.

:func:`generate` is what ``tmpc data`` runs. The instances ``0..n-1`` are cut
into chunks of ``chunk_size`` consecutive instances; a chunk is the unit of
work, of parallelism and of resuming:

* **Sampling.** Chunk ``k`` draws its parameters with its own seed
  ``SeedSequence(seed, spawn_key=(k,))`` (:func:`tmpc.datasets.chunks.chunk_seed`): with the
  ``random`` sampler ``θ = robot.sample(count, chunk_seed)``; with
  ``closed_loop`` the MPC itself runs episodes of ``episode_steps`` from
  ``robot.initial_states(episodes, chunk_seed)`` and every visited θ is an
  instance (the distribution an MPC meets in use). The data therefore depend on
  ``(robot config, generation config)`` only, never on the number of workers
  or on interruptions.
* **Certification.** Every instance is solved by ``solver`` through
  :func:`tmpc.solvers.solve`, which checks the KKT conditions at the dataset's
  tolerance profile; an answer that does not certify is retried with each of
  ``fallback_solvers`` in turn. An instance none certifies is logged (chunk
  log, ``failures.json``, the card) and never stored. Labels come from the
  certificate: ``active`` (slack ≤ ``tolerances.active``) and
  ``strongly_active`` (also dual > ``tolerances.strong``).
* **Storage.** :func:`tmpc.datasets.store.write_chunk` writes each chunk atomically
  (temporary file + rename) and deterministically; ``dataset.json`` is written
  before any chunk and checked on resume, so a resumed run yields exactly the
  files of an uninterrupted one.
* **Scale-out.** Tasks carry configs, not objects (:class:`RobotSpec` + the
  config + the chunk index): workers rebuild the robot themselves, locally
  (``workers`` processes) or on a Dask cluster (``scheduler`` address); see
  :mod:`tmpc.datasets.executors`. The work of one chunk is :mod:`tmpc.datasets.chunks`.

>>> from tmpc.datasets.generate import generate
>>> from tmpc.datasets.spec import GenerationConfig
>>> report = generate("crazyflie", "data/crazyflie", GenerationConfig(n=20000))  # doctest: +SKIP
>>> report.stored, report.failed  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.config import to_dict
from tmpc.datasets.chunks import ChunkResult, cached_robot, plan_chunks, solve_chunk
from tmpc.datasets.executors import run_tasks
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.datasets.store import CHUNK_DIR, chunk_path, write_chunk, write_json
from tmpc.errors import ConfigError
from tmpc.provenance import write_run_info
from tmpc.robots.base import Robot

__all__ = [
    "GenerationReport",
    "check_out_folder",
    "generate",
    "prepare_folder",
    "robot_meta",
]


def robot_meta(spec: RobotSpec, robot: Robot, config: GenerationConfig) -> dict[str, Any]:
    """Content of ``dataset.json``: what the data depend on, plus the problem's shape."""
    rows = robot.qp.rows
    return {
        "format": 1,
        "robot": robot.name,
        "robot_spec": spec.name,
        "robot_overrides": spec.overrides,
        "robot_config": to_dict(robot.config),
        "generation": to_dict(config),
        "seed": config.seed,
        "n_params": robot.n_params,
        "n_variables": robot.qp.n,
        "n_rows": robot.qp.m,
        "n_equalities": robot.qp.p,
        "parameter_names": list(robot.layout.names),
        "row_labels": [rows.label(i) for i in range(rows.m)],
    }


#: Keys of ``dataset.json`` that must match for a run to resume a folder.
_RESUME_KEYS = (
    "format",
    "robot",
    "robot_spec",
    "robot_config",
    "generation",
    "n_params",
    "n_variables",
    "n_rows",
    "n_equalities",
    "row_labels",
)


def check_out_folder(folder: Path) -> None:
    """Raise :class:`ConfigError` when ``folder`` cannot hold (or resume) a dataset."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file; give a folder for the dataset")
    if folder.is_dir() and not (folder / "dataset.json").exists() and any(folder.iterdir()):
        raise ConfigError(
            f"--out {folder} is a non-empty folder that holds no tmpc dataset "
            "(no dataset.json); use another --out or empty the folder"
        )


def prepare_folder(folder: Path, meta: dict[str, Any]) -> bool:
    """Create ``folder`` with ``dataset.json``, or check it for a resume.

    Returns True when resuming an existing dataset. Raises
    :class:`ConfigError` when ``folder`` is a file, a foreign non-empty
    folder, or a dataset generated with another config.
    """
    check_out_folder(folder)
    meta_path = folder / "dataset.json"
    if not meta_path.exists():
        (folder / CHUNK_DIR).mkdir(parents=True, exist_ok=True)
        write_json(meta_path, meta)
        return False
    try:
        old = json.loads(meta_path.read_text())
    except json.JSONDecodeError as error:
        raise ConfigError(
            f"{meta_path} is not valid JSON ({error}); delete {folder} to regenerate the dataset"
        ) from error
    new = json.loads(json.dumps(meta, sort_keys=True, default=str))
    changed = [key for key in _RESUME_KEYS if old.get(key) != new.get(key)]
    if changed:
        details = "; ".join(_difference(key, old.get(key), new.get(key)) for key in changed)
        raise ConfigError(
            f"{folder} holds a dataset generated with another config ({details}); use another "
            f"--out, or delete {folder} to regenerate it with this config"
        )
    (folder / CHUNK_DIR).mkdir(exist_ok=True)
    return True


def _difference(key: str, old: Any, new: Any) -> str:
    if isinstance(old, dict) and isinstance(new, dict):
        fields = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
        return ", ".join(f"{key}.{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in fields)
    if isinstance(old, list) and isinstance(new, list) and len(old) > 8:
        return f"{key} differs"
    return f"{key}: {old!r} there, {new!r} now"


@dataclass(frozen=True)
class GenerationReport:
    """What :func:`generate` did.

    Attributes
    ----------
    folder: the dataset folder.
    resumed: True when an existing partial dataset was continued.
    chunks_written: chunks computed by this call.
    chunks_reused: chunks already present (from an earlier, interrupted run).
    stored: certified instances in the dataset.
    failed: instances no solver certified (listed in ``failures.json``).
    wall_time: seconds this call took (sampling, solving, writing, card).
    card: the dataset card (:func:`tmpc.datasets.card.build_card`).
    """

    folder: Path
    resumed: bool
    chunks_written: int
    chunks_reused: int
    stored: int
    failed: int
    wall_time: float
    card: dict[str, Any]


ChunkHook = Callable[[ChunkResult], None]


def generate(
    robot: str | RobotSpec,
    out: Path | str,
    config: GenerationConfig | None = None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    quiet: bool = False,
    on_chunk: ChunkHook | None = None,
) -> GenerationReport:
    """Generate (or resume) the dataset of ``robot`` in ``out``.

    Parameters
    ----------
    robot:
        A registry name or a :class:`RobotSpec` (name/import path + overrides).
    out:
        The dataset folder (created; an existing one is resumed when its
        ``dataset.json`` matches, otherwise :class:`ConfigError`).
    config:
        The generation config (defaults: :class:`GenerationConfig`).
    workers:
        Local worker processes (1: in this process).
    scheduler:
        Address of a Dask distributed scheduler; its workers run the chunks.
    quiet:
        No progress bar.
    on_chunk:
        Called after each chunk is written (progress hooks, tests).
    """
    from tqdm import tqdm

    from tmpc.datasets.card import write_card

    start, load_start = time.perf_counter(), os.getloadavg()
    spec = robot if isinstance(robot, RobotSpec) else RobotSpec(robot)
    config = config or GenerationConfig()
    folder = Path(out)
    check_out_folder(folder)
    built = cached_robot(spec)  # unknown robot, bad override, missing data: fail here
    config.check_solvers()
    meta = robot_meta(spec, built, config)
    resumed = prepare_folder(folder, meta)
    for stale in (folder / CHUNK_DIR).glob(".chunk_*.tmp"):  # left by a killed run
        stale.unlink()
    tasks = plan_chunks(spec, config)
    pending = [t for t in tasks if not chunk_path(folder, t.first).exists()]
    done = config.n - sum(t.count for t in pending)
    bar = tqdm(total=config.n, initial=done, unit="QP", desc=built.name, disable=quiet or None)
    with bar:
        for result in run_tasks(solve_chunk, pending, workers=workers, scheduler=scheduler):
            first = result.task.first
            write_json(chunk_path(folder, first, ".json"), result.log())
            write_chunk(chunk_path(folder, first), result.arrays)  # its presence = chunk done
            bar.update(result.task.count)
            if on_chunk is not None:
                on_chunk(result)
    failures = _collect_failures(folder)
    write_json(folder / "failures.json", failures)
    run = {
        "wall_time_s": round(time.perf_counter() - start, 3),
        "workers": workers,
        "scheduler": scheduler,
        "chunks_written": len(pending),
        "chunks_reused": len(tasks) - len(pending),
        "load_average_start": [round(x, 2) for x in load_start],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
    }
    card = write_card(folder, run)
    write_run_info(folder, meta, command="tmpc data", **run)
    return GenerationReport(
        folder=folder,
        resumed=resumed,
        chunks_written=len(pending),
        chunks_reused=len(tasks) - len(pending),
        stored=card["instances"]["stored"],
        failed=len(failures),
        wall_time=time.perf_counter() - start,
        card=card,
    )


def _collect_failures(folder: Path) -> list[dict[str, Any]]:
    failures = []
    for log in sorted((folder / CHUNK_DIR).glob("chunk_*.json")):
        failures.extend(json.loads(log.read_text())["failures"])
    return sorted(failures, key=lambda f: f["index"])
