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
  (temporary file + rename) and deterministically, with the SHA-256 checksum of
  its arrays inside the file (:mod:`tmpc.datasets.chunkfile`); its log
  ``chunk_<first>.json`` is written just before it. ``dataset.json`` is written
  before any chunk (with ``chunk_checksum``, the checksum scheme) and checked
  on resume, so a resumed run yields exactly the files of an uninterrupted one.
* **Resuming.** A rerun with the same arguments checks every chunk already
  there (archive readable, checksum, its own instances only, log present and
  describing it) and computes again every chunk that is missing or fails a
  check: a chunk whose ``.npz`` or log is missing, a truncated or damaged
  ``.npz``, one whose arrays no longer match their checksum, an unreadable
  log. Each chunk found faulty is reported (a :class:`UserWarning` naming the
  file and what is wrong, and :attr:`GenerationReport.regenerated`) and then
  overwritten atomically; the bad file is not kept. Regenerating is safe
  because chunk ``k``'s seed depends on ``(seed, k)`` only: the new chunk holds
  the data first written (only its log's timings differ). Chunks without a
  checksum in a dataset written before checksums existed (no
  ``chunk_checksum`` in its ``dataset.json``) are kept as they are; readers
  warn that they are unverified. A corrupt ``dataset.json`` is refused
  (:class:`~tmpc.errors.CorruptDataError`): it is what says how the chunks
  were made.
* **Scale-out.** Tasks carry configs, not objects (:class:`RobotSpec` + the
  config + the chunk index): workers rebuild the robot themselves, locally
  (``workers`` processes) or on a Dask cluster (``scheduler`` address); see
  :mod:`tmpc.datasets.executors`. The work of one chunk is :mod:`tmpc.datasets.chunks`.

>>> from tmpc.datasets.generate import generate
>>> from tmpc.datasets.spec import GenerationConfig
>>> config = GenerationConfig(n=20000, sampler="closed_loop")  # datasets/<protocol>/<robot>
>>> report = generate("crazyflie", "datasets/closed_loop/crazyflie", config)  # doctest: +SKIP
>>> report.stored, report.failed  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.config import progress_bar, to_dict
from tmpc.datasets.chunks import ChunkResult, ChunkTask, cached_robot, plan_chunks, solve_chunk
from tmpc.datasets.executors import run_tasks
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.datasets.store import (
    ARRAYS,
    CHECKSUM_SCHEME,
    CHUNK_DIR,
    EXTRA_ARRAYS,
    check_chunk_arrays,
    chunk_path,
    read_chunk,
    read_chunk_log,
    read_chunk_logs,
    read_meta,
    write_chunk,
    write_json,
)
from tmpc.errors import ConfigError, CorruptDataError, DataNotFoundError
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
        "chunk_checksum": CHECKSUM_SCHEME,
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
    """Raise :class:`ConfigError` when ``folder`` cannot hold (or resume) a dataset.

    Refused: a file, a non-empty folder without ``dataset.json``, and a path
    whose nearest existing folder is a file or not writable. (Places such as
    ``/proc`` where even root cannot create a folder are caught by
    :func:`prepare_folder` when it creates it.)
    """
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file; give a folder for the dataset")
    if folder.is_dir() and not (folder / "dataset.json").exists() and any(folder.iterdir()):
        raise ConfigError(
            f"--out {folder} is a non-empty folder that holds no tmpc dataset "
            "(no dataset.json); use another --out or empty the folder"
        )
    absolute = folder.absolute()
    existing = next(p for p in (absolute, *absolute.parents) if os.path.exists(p))
    if not existing.is_dir():
        raise ConfigError(f"--out {folder} lies under {existing}, a file; give a folder path")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(
            f"--out {folder}: {existing} is not writable; give an --out in a folder you can "
            "write to"
        )


def prepare_folder(folder: Path, meta: dict[str, Any]) -> bool:
    """Create ``folder`` with ``dataset.json``, or check it for a resume.

    Returns True when resuming an existing dataset. Raises
    :class:`ConfigError` when ``folder`` is a file, a foreign non-empty
    folder, a place where no folder can be created, or a dataset generated
    with another config, and :class:`CorruptDataError` when its
    ``dataset.json`` is unreadable.
    """
    check_out_folder(folder)
    meta_path = folder / "dataset.json"
    if not meta_path.exists():
        try:
            (folder / CHUNK_DIR).mkdir(parents=True, exist_ok=True)
            write_json(meta_path, meta)
        except OSError as error:
            raise ConfigError(
                f"--out {folder}: cannot create the dataset folder there "
                f"({error.strerror or error}); give an --out in a folder you can write to"
            ) from error
        return False
    old = read_meta(folder)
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
    regenerated: chunks found faulty on resume and computed again, one line
        each naming the file and what was wrong (also warned; counted in
        ``chunks_written``).
    """

    folder: Path
    resumed: bool
    chunks_written: int
    chunks_reused: int
    stored: int
    failed: int
    wall_time: float
    card: dict[str, Any]
    regenerated: tuple[str, ...] = ()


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
        The dataset folder (created; resumed when its ``dataset.json`` matches,
        else :class:`ConfigError`; see "Resuming" in the module docstring).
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
    from tmpc.datasets.card import write_card

    start, load_start = time.perf_counter(), os.getloadavg()
    spec = robot if isinstance(robot, RobotSpec) else RobotSpec(robot)
    config, folder = config or GenerationConfig(), Path(out)
    check_out_folder(folder)
    built = cached_robot(spec)  # unknown robot, bad override, missing data: fail here
    config.check_solvers()
    meta = robot_meta(spec, built, config)
    resumed = prepare_folder(folder, meta)
    tasks = plan_chunks(spec, config)
    pending, regenerated = _pending_tasks(folder, tasks, "chunk_checksum" in read_meta(folder))
    _compute(folder, pending, built.name, config.n, workers, scheduler, quiet, on_chunk)
    failures = _collect_failures(folder)
    write_json(folder / "failures.json", failures)
    run = _run_facts(start, load_start, workers, scheduler, len(pending), len(tasks))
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
        regenerated=tuple(regenerated),
    )


def _run_facts(
    start: float,
    load_start: tuple[float, float, float],
    workers: int,
    scheduler: str | None,
    written: int,
    planned: int,
) -> dict[str, Any]:
    """What ``run.json`` and the card record of this invocation."""
    return {
        "wall_time_s": round(time.perf_counter() - start, 3),
        "workers": workers,
        "scheduler": scheduler,
        "chunks_written": written,
        "chunks_reused": planned - written,
        "load_average_start": [round(x, 2) for x in load_start],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
    }


def _compute(
    folder: Path,
    tasks: Sequence[ChunkTask],
    name: str,
    n: int,
    workers: int,
    scheduler: str | None,
    quiet: bool,
    on_chunk: ChunkHook | None,
) -> None:
    """Compute ``tasks`` and write each chunk: its log, then its ``.npz`` (its presence = done)."""
    done = n - sum(t.count for t in tasks)
    bar = progress_bar(total=n, initial=done, unit="QP", desc=name, quiet=quiet)
    with bar:
        for result in run_tasks(solve_chunk, tasks, workers=workers, scheduler=scheduler):
            first = result.task.first
            write_json(chunk_path(folder, first, ".json"), result.log())
            write_chunk(chunk_path(folder, first), result.arrays)
            bar.update(result.task.count)
            if on_chunk is not None:
                on_chunk(result)


def _chunk_problem(folder: Path, task: ChunkTask, require_checksum: bool) -> str | None:
    """What is wrong with the files of an existing chunk; None when they are complete and valid."""
    npz, log_path = chunk_path(folder, task.first), chunk_path(folder, task.first, ".json")
    if not log_path.is_file():
        return f"its log {log_path.name} is missing"
    try:
        arrays, _ = read_chunk(npz, require_checksum=require_checksum)
        check_chunk_arrays(
            npz, arrays, (*ARRAYS, *EXTRA_ARRAYS), range(task.first, task.first + task.count)
        )
        log = read_chunk_log(log_path)
    except CorruptDataError as error:
        return error.reason or str(error)
    except DataNotFoundError as error:  # arrays of another tmpc version
        return str(error)
    expected = {"chunk": task.chunk, "first": task.first, "count": task.count}
    expected["stored"] = int(arrays["index"].size)
    wrong = [
        f"{key} {log[key]!r}, not {value!r}" for key, value in expected.items() if log[key] != value
    ]
    if wrong:
        return f"its log {log_path.name} describes another chunk ({', '.join(wrong)})"
    return None


def _pending_tasks(
    folder: Path, tasks: Sequence[ChunkTask], require_checksum: bool
) -> tuple[list[ChunkTask], list[str]]:
    """The tasks whose chunk must be computed, and a line on each faulty chunk among them.

    A chunk not yet written is pending silently; one whose files fail a check
    (:func:`_chunk_problem`) is pending too, and warned about. Temporary
    files left by a killed run are deleted.
    """
    for stale in (folder / CHUNK_DIR).glob(".chunk_*.tmp"):  # left by a killed run
        stale.unlink(missing_ok=True)
    pending, regenerated = [], []
    for task in tasks:
        npz = chunk_path(folder, task.first)
        problem = _chunk_problem(folder, task, require_checksum) if npz.exists() else None
        if problem is not None:
            line = f"{npz}: {problem}"
            regenerated.append(line)
            warnings.warn(
                f"{line}; regenerating chunk {task.chunk} (instances {task.first}.."
                f"{task.first + task.count - 1}): its seed is fixed, so its data come out as "
                "first written",
                UserWarning,
                stacklevel=4,
            )
        if problem is not None or not npz.exists():
            pending.append(task)
    return pending, regenerated


def _collect_failures(folder: Path) -> list[dict[str, Any]]:
    failures = [failure for log in read_chunk_logs(folder) for failure in log["failures"]]
    return sorted(failures, key=lambda f: f["index"])
