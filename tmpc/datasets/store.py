"""Datasets of certified QP solutions with their active sets.

A dataset folder (written by ``tmpc data``, see :mod:`tmpc.datasets.generate`) holds

* ``chunks/chunk_<first index>.npz`` — consecutive instances, each chunk with
  the arrays of :data:`ARRAYS` and :data:`EXTRA_ARRAYS` (instance ``index``
  first, so resuming never duplicates one), written atomically and
  byte-for-byte deterministically by :func:`write_chunk`;
* ``chunks/chunk_<first index>.json`` — the chunk's log: failed instances,
  solve times, seconds spent (what varies between runs stays out of the
  ``.npz``);
* ``failures.json`` — the instances no solver certified (never stored);
* ``dataset.json`` — the robot, its config and the generation config (written
  first, checked on resume);
* ``card.json`` and ``card.md`` — the dataset card (statistics, machine);
* ``run.json`` — commit, versions, CPU (:mod:`tmpc.provenance`).

:func:`load_dataset` concatenates the chunks in index order into a
:class:`Dataset`; :meth:`Dataset.split` is the 80/20 train/test split (with a
validation part carved from the training 80 %) every model and benchmark uses.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import DataNotFoundError

__all__ = [
    "ARRAYS",
    "EXTRA_ARRAYS",
    "Dataset",
    "Split",
    "chunk_path",
    "load_arrays",
    "load_dataset",
    "split_indices",
    "write_chunk",
    "write_json",
]

#: Arrays of every chunk: name → description (shape per instance).
ARRAYS: dict[str, str] = {
    "index": "instance index in the sampled sequence (int64)",
    "theta": "(d,) MPC parameter θ",
    "active": "(m,) bool: rows with slack <= tolerances.active (the labels)",
    "strongly_active": "(m,) bool: active rows with dual > tolerances.strong",
    "z": "(n,) optimal decision vector z*",
    "y": "(m,) inequality duals (>= 0)",
    "objective": "optimal objective ½z*ᵀPz* + qᵀz*",
    "solver": "name of the solver whose answer was certified (str)",
    "primal_residual": "certificate primal residual",
    "dual_residual": "certificate stationarity residual",
    "duality_gap": "certificate duality gap",
}

#: Further arrays of every chunk (read with :func:`load_arrays`, not part of :class:`Dataset`).
EXTRA_ARRAYS: dict[str, str] = {
    "dual_sign": "certificate max(-y, 0)",
    "complementarity": "certificate max_i |y_i| |slack_i|",
    "iterations": "iterations reported by the certifying solver (int64, -1 when unknown)",
    "attempts": "solvers tried until one certified (int64; 1: the first solver)",
    "polished": "bool: answer replaced by the exact KKT solution on its active set",
}

CHUNK_DIR = "chunks"
_CHUNK_GLOB = "chunk_*.npz"
#: Fixed time stamp of the zip members, so that equal arrays give equal files.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def chunk_path(folder: Path | str, first: int, suffix: str = ".npz") -> Path:
    """``folder/chunks/chunk_<first:09d><suffix>``: the file of the chunk starting at ``first``."""
    return Path(folder) / CHUNK_DIR / f"chunk_{first:09d}{suffix}"


def _replace_atomically(path: Path, write: Any) -> None:
    """Write ``path`` through a hidden temporary file in the same folder, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def write_chunk(path: Path | str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` as a compressed ``.npz`` atomically and deterministically.

    Same arrays → same bytes (the zip members carry a fixed time stamp, unlike
    ``numpy.savez``), and a reader never sees a half-written file: the data go
    to a temporary file that is renamed over ``path`` once complete.
    """

    def write(handle: Any) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, value in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)

    _replace_atomically(Path(path), write)


def write_json(path: Path | str, content: Any) -> None:
    """Write ``content`` as indented JSON (sorted keys) atomically."""
    text = json.dumps(content, indent=2, sort_keys=True, default=str) + "\n"
    _replace_atomically(Path(path), lambda handle: handle.write(text.encode()))


@dataclass(frozen=True)
class Split:
    """Instance indices (into the dataset arrays) of each part of the split."""

    train: NDArray[np.int64]
    validation: NDArray[np.int64]
    test: NDArray[np.int64]


def split_indices(
    n: int, seed: int = 0, test_fraction: float = 0.2, validation_fraction: float = 0.1
) -> Split:
    """The paper's 80/20 split, with ``validation_fraction`` of all taken from the 80 %.

    Deterministic in ``(n, seed)``; the fractions are of the whole dataset.
    """
    order = np.random.default_rng(seed).permutation(n)
    n_test = round(n * test_fraction)
    n_val = round(n * validation_fraction)
    test = np.sort(order[:n_test])
    validation = np.sort(order[n_test : n_test + n_val])
    train = np.sort(order[n_test + n_val :])
    return Split(train, validation, test)


@dataclass(frozen=True, eq=False)
class Dataset:
    """A loaded dataset: one row per certified instance.

    Attributes
    ----------
    robot:
        Robot name (``"upkie"``, ``"crazyflie"``, ``"atlas"``).
    robot_config:
        The robot config the instances were generated with (plain dict).
    theta, active, strongly_active, z, y, objective, solver, primal_residual,
    dual_residual, duality_gap, index:
        The arrays of :data:`ARRAYS`, stacked over instances.
    meta:
        Content of ``dataset.json`` (generation config, sampler, seed).
    path:
        The folder it was read from.
    """

    robot: str
    robot_config: dict[str, Any]
    index: NDArray[np.int64]
    theta: NDArray[np.float64]
    active: NDArray[np.bool_]
    strongly_active: NDArray[np.bool_]
    z: NDArray[np.float64]
    y: NDArray[np.float64]
    objective: NDArray[np.float64]
    solver: NDArray[np.str_]
    primal_residual: NDArray[np.float64]
    dual_residual: NDArray[np.float64]
    duality_gap: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    @property
    def fingerprint(self) -> str:
        """SHA-256 (first 16 hex digits) of θ and the labels: identifies the data exactly."""
        digest = hashlib.sha256()
        for array in (self.index, self.theta, self.active, self.z):
            digest.update(np.ascontiguousarray(array).tobytes())
        digest.update(self.robot.encode())
        return digest.hexdigest()[:16]

    def split(self, seed: int = 0) -> Split:
        """The 80/20 train/test split (validation 10 % of all, from the train part)."""
        return split_indices(len(self), seed)

    def subset(self, rows: NDArray[np.int64]) -> Dataset:
        """The instances ``rows`` (positions in this dataset) as a new Dataset."""
        arrays = {name: getattr(self, name)[rows] for name in ARRAYS}
        return Dataset(self.robot, self.robot_config, meta=self.meta, path=self.path, **arrays)


def _chunk_files(folder: Path) -> list[Path]:
    chunks = sorted((folder / CHUNK_DIR).glob(_CHUNK_GLOB))
    if not chunks:
        raise DataNotFoundError(
            f"{folder} holds no chunks yet; run (or resume) `tmpc data` with --out {folder}"
        )
    return chunks


def load_arrays(path: Path | str, names: Iterable[str]) -> dict[str, np.ndarray]:
    """The chunk arrays ``names`` of a dataset folder, concatenated in index order."""
    folder = Path(path)
    wanted = ["index", *(name for name in names if name != "index")]
    parts: dict[str, list[np.ndarray]] = {name: [] for name in wanted}
    for chunk in _chunk_files(folder):
        with np.load(chunk, allow_pickle=False) as archive:
            missing = [name for name in wanted if name not in archive.files]
            if missing:
                raise DataNotFoundError(
                    f"{chunk} lacks the array(s) {', '.join(missing)}; it was written by "
                    "another version of tmpc: regenerate the dataset"
                )
            for name in wanted:
                parts[name].append(archive[name])
    arrays = {name: np.concatenate(values) for name, values in parts.items()}
    order = np.argsort(arrays["index"], kind="stable")
    arrays = {name: value[order] for name, value in arrays.items()}
    if np.any(np.diff(arrays["index"]) == 0):
        raise DataNotFoundError(
            f"{folder} holds duplicated instances (overlapping chunks); delete the folder "
            "and regenerate it"
        )
    return arrays


def load_dataset(path: Path | str) -> Dataset:
    """Read a dataset folder written by ``tmpc data``."""
    folder = Path(path)
    meta_path = folder / "dataset.json"
    if not meta_path.exists():
        raise DataNotFoundError(
            f"{folder} is not a tmpc dataset (no dataset.json); create it with "
            f"`tmpc data --robot ROBOT --out {folder}`"
        )
    meta = json.loads(meta_path.read_text())
    arrays = load_arrays(folder, ARRAYS)
    return Dataset(
        robot=str(meta["robot"]),
        robot_config=dict(meta.get("robot_config", {})),
        meta=meta,
        path=folder,
        **arrays,
    )
