"""Datasets of certified QP solutions with their active sets.

A dataset folder (written by ``tmpc data``, see :mod:`tmpc.datasets.generate`) holds

* ``chunks/chunk_<first index>.npz`` — consecutive instances, each chunk with
  the arrays of :data:`ARRAYS` and :data:`EXTRA_ARRAYS` (instance ``index``
  first, so resuming never duplicates one), written atomically and
  byte-for-byte deterministically, with the checksum of its arrays, by
  :func:`write_chunk` (:mod:`tmpc.datasets.chunkfile`);
* ``chunks/chunk_<first index>.json`` — the chunk's log: failed instances,
  solve times, seconds spent (what varies between runs stays out of the
  ``.npz``);
* ``failures.json`` — the instances no solver certified (never stored);
* ``dataset.json`` — the robot, its config and the generation config (written
  first, checked on resume), and ``chunk_checksum``, the checksum scheme of
  its chunks (absent in datasets written before chunks had checksums);
* ``card.json`` and ``card.md`` — the dataset card (statistics, machine);
* ``run.json`` — commit, versions, CPU (:mod:`tmpc.provenance`).

:func:`load_dataset` concatenates the chunks in index order into a
:class:`Dataset`; :meth:`Dataset.split` is the 80/20 train/test split (with a
validation part carved from the training 80 %) every model and benchmark uses.

**Checks on every read.** :func:`load_dataset` and :func:`load_arrays` (what
training, benchmarks and the card read through) verify each chunk's checksum,
that every chunk ``dataset.json`` plans is there and no other, and that each
chunk holds only its own instances. A truncated, damaged or altered chunk, or
an unreadable ``dataset.json``, raises :class:`~tmpc.errors.CorruptDataError`
naming the file and the fix; a missing chunk raises
:class:`~tmpc.errors.DataNotFoundError`. Chunks of a dataset written before
checksums existed (its ``dataset.json`` has no ``chunk_checksum``) that carry
none load unverified, with one :class:`UserWarning` per read saying how to
regenerate them; a chunk without a checksum in a dataset that records them is
corrupt.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.datasets.chunkfile import (
    CHECKSUM_SCHEME,
    CHUNK_DIR,
    chunk_path,
    read_chunk,
    read_chunk_log,
    regenerate_hint,
    write_chunk,
    write_json,
)
from tmpc.errors import ConfigError, CorruptDataError, DataNotFoundError

__all__ = [
    "ARRAYS",
    "CHECKSUM_SCHEME",
    "CHUNK_DIR",
    "EXTRA_ARRAYS",
    "Dataset",
    "Split",
    "check_chunk_arrays",
    "chunk_path",
    "chunk_plan",
    "load_arrays",
    "load_dataset",
    "read_chunk_logs",
    "read_meta",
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

_CHUNK_GLOB = "chunk_*.npz"


@dataclass(frozen=True)
class Split:
    """Instance indices (into the dataset arrays) of each part of the split."""

    train: NDArray[np.int64]
    validation: NDArray[np.int64]
    test: NDArray[np.int64]


def split_indices(
    n: int,
    seed: int = 0,
    test_fraction: float = 0.2,
    validation_fraction: float = 0.1,
    groups: NDArray[np.int64] | None = None,
) -> Split:
    """The paper's 80/20 split, with ``validation_fraction`` of all taken from the 80 %.

    ``groups`` (``(n,)`` integers, e.g. the episode of each instance) keeps every
    group in one part: the fractions are then of the groups, and the groups are
    shuffled instead of the instances. Without it every instance is its own group.
    Deterministic in ``(n, seed, groups)``; with distinct groups the split is the
    same as without them.
    """
    if groups is None:
        labels, members = np.arange(n), None
    else:
        groups = np.asarray(groups)
        if groups.shape != (n,):
            raise ConfigError(f"split_indices: groups has shape {groups.shape}, expected ({n},)")
        labels, members = np.unique(groups, return_inverse=True)
    order = np.random.default_rng(seed).permutation(labels.size)
    n_test = round(labels.size * test_fraction)
    n_val = round(labels.size * validation_fraction)
    parts = (order[:n_test], order[n_test : n_test + n_val], order[n_test + n_val :])
    if members is None:
        test, validation, train = (np.sort(part) for part in parts)
    else:
        test, validation, train = (np.flatnonzero(np.isin(members, part)) for part in parts)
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

    @property
    def protocol(self) -> str:
        """``closed_loop`` or ``iid``: the protocol of the sampler that made the data."""
        from tmpc.datasets.spec import protocol_of

        return protocol_of(self.meta.get("generation", {}).get("sampler", "random"))

    @property
    def episodes(self) -> NDArray[np.int64]:
        """``(N,)`` episode of each instance (closed loop: ``index // episode_steps``;
        i.i.d.: the instance's own index, every instance its own episode)."""
        if self.protocol != "closed_loop":
            return self.index
        return self.index // int(self.meta["generation"]["episode_steps"])

    @property
    def steps(self) -> NDArray[np.int64]:
        """``(N,)`` time step of each instance within its episode (0 for i.i.d. data)."""
        if self.protocol != "closed_loop":
            return np.zeros_like(self.index)
        return self.index % int(self.meta["generation"]["episode_steps"])

    def split(self, seed: int = 0) -> Split:
        """The 80/20 train/test split (validation 10 % of all, from the train part), by
        episode: a closed-loop episode lies wholly in one part."""
        return split_indices(len(self), seed, groups=self.episodes)

    def subset(self, rows: NDArray[np.int64]) -> Dataset:
        """The instances ``rows`` (positions in this dataset) as a new Dataset."""
        arrays = {name: getattr(self, name)[rows] for name in ARRAYS}
        return Dataset(self.robot, self.robot_config, meta=self.meta, path=self.path, **arrays)


def read_meta(folder: Path | str) -> dict[str, Any]:
    """The content of ``folder/dataset.json``.

    Raises :class:`DataNotFoundError` when there is none and
    :class:`CorruptDataError` when it is not valid JSON or names no robot.
    """
    folder = Path(folder)
    path = folder / "dataset.json"
    if not path.is_file():
        raise DataNotFoundError(
            f"{folder} is not a tmpc dataset (no dataset.json); create it with "
            f"`tmpc data --robot ROBOT --out {folder}`"
        )
    fix = (
        "it records how the data were generated and cannot be rebuilt from the chunks: "
        f"restore it from a copy, or delete {folder} and rerun `tmpc data` with the "
        f"arguments that made it (--out {folder}) to regenerate the dataset"
    )
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError
        reason = f"not valid JSON ({error})"
        raise CorruptDataError(f"{path} is corrupt: {reason}; {fix}", str(path), reason) from error
    if not isinstance(meta, dict) or not isinstance(meta.get("robot"), str):
        reason = "it names no robot"
        raise CorruptDataError(f"{path} is corrupt: {reason}; {fix}", str(path), reason)
    return meta


def chunk_plan(meta: Mapping[str, Any]) -> list[range] | None:
    """The instances of every chunk ``dataset.json`` plans, in order; None when it does not say."""
    generation = meta.get("generation")
    if not isinstance(generation, dict):
        return None
    n, size = generation.get("n"), generation.get("chunk_size")
    if not (isinstance(n, int) and isinstance(size, int) and n > 0 and size > 0):
        return None
    return [range(first, min(first + size, n)) for first in range(0, n, size)]


def _names(paths: Sequence[Path], shown: int = 5) -> str:
    more = f" and {len(paths) - shown} more" if len(paths) > shown else ""
    return ", ".join(p.name for p in paths[:shown]) + more


def _chunk_files(folder: Path, meta: Mapping[str, Any] | None) -> list[tuple[Path, range | None]]:
    """The chunk files with the instances each must hold (None: unknown, no plan)."""
    found = sorted((folder / CHUNK_DIR).glob(_CHUNK_GLOB))
    plan = chunk_plan(meta) if meta is not None else None
    expected = {chunk_path(folder, r.start): r for r in plan or ()}
    missing = [path for path in expected if not path.is_file()]
    if not found or (plan is not None and len(missing) == len(expected)):
        raise DataNotFoundError(
            f"{folder} holds no chunks yet; run (or resume) `tmpc data` with --out {folder}"
        )
    if plan is None:
        return [(path, None) for path in found]
    if missing:
        raise DataNotFoundError(
            f"{folder} is incomplete: {len(missing)} of its {len(expected)} chunks are missing "
            f"({_names(missing)}); rerun `tmpc data` with the same arguments (--out {folder}) "
            "to generate them"
        )
    stray = [path for path in found if path not in expected]
    if stray:
        raise CorruptDataError(
            f"{folder / CHUNK_DIR} holds chunk files its dataset.json does not plan "
            f"({_names(stray)}): they come from another dataset; delete them",
            str(stray[0]),
            "not a chunk of this dataset",
        )
    return list(expected.items())


def check_chunk_arrays(
    path: Path, arrays: Mapping[str, NDArray[Any]], names: Iterable[str], instances: range | None
) -> None:
    """Raise unless the chunk ``path`` has the arrays ``names``, only of its own ``instances``."""
    missing = [name for name in names if name not in arrays]
    if missing:
        raise DataNotFoundError(
            f"{path} lacks the array(s) {', '.join(missing)}; it was written by another "
            f"version of tmpc: {regenerate_hint(path)}"
        )
    index = arrays["index"]
    if instances is None or index.size == 0:
        return
    if index.min() < instances.start or index.max() >= instances.stop:
        reason = (
            f"it holds instances {index.min()}..{index.max()}, not only its own "
            f"{instances.start}..{instances.stop - 1} (a chunk of another dataset?)"
        )
        raise CorruptDataError(
            f"{path} is corrupt: {reason}; {regenerate_hint(path)}", str(path), reason
        )


def _warn_unverified(folder: Path, unverified: list[Path], total: int) -> None:
    warnings.warn(
        f"{folder}: {len(unverified)} of its {total} chunks ({_names(unverified)}) were written "
        "by a tmpc without chunk checksums and load unverified; to have them verified, delete "
        f"them and rerun `tmpc data` with the same arguments (--out {folder}): the chunks are "
        "regenerated with checksums (same seeds, same data)",
        UserWarning,
        stacklevel=4,
    )


def _load_arrays(
    folder: Path, meta: Mapping[str, Any] | None, names: Iterable[str]
) -> dict[str, np.ndarray]:
    wanted = ["index", *(name for name in names if name != "index")]
    parts: dict[str, list[np.ndarray]] = {name: [] for name in wanted}
    required = meta is not None and "chunk_checksum" in meta
    chunks = _chunk_files(folder, meta)
    unverified = []
    for chunk, instances in chunks:
        arrays, verified = read_chunk(chunk, require_checksum=required)
        check_chunk_arrays(chunk, arrays, wanted, instances)
        if not verified:
            unverified.append(chunk)
        for name in wanted:
            parts[name].append(arrays[name])
    if unverified:
        _warn_unverified(folder, unverified, len(chunks))
    arrays = {name: np.concatenate(values) for name, values in parts.items()}
    order = np.argsort(arrays["index"], kind="stable")
    arrays = {name: value[order] for name, value in arrays.items()}
    if np.any(np.diff(arrays["index"]) == 0):
        raise DataNotFoundError(
            f"{folder} holds duplicated instances (overlapping chunks); delete the folder "
            "and regenerate it"
        )
    return arrays


def load_arrays(path: Path | str, names: Iterable[str]) -> dict[str, np.ndarray]:
    """The chunk arrays ``names`` of a dataset folder, concatenated in index order.

    Every chunk is verified (see the module docstring): :class:`CorruptDataError`
    or :class:`DataNotFoundError` name the file at fault and the fix.
    """
    folder = Path(path)
    meta = read_meta(folder) if (folder / "dataset.json").exists() else None
    return _load_arrays(folder, meta, names)


def load_dataset(path: Path | str) -> Dataset:
    """Read a dataset folder written by ``tmpc data``, verifying every chunk.

    Raises :class:`DataNotFoundError` (no dataset, missing chunks) or
    :class:`CorruptDataError` (corrupt ``dataset.json`` or chunk), each naming
    the file and the fix.
    """
    folder = Path(path)
    meta = read_meta(folder)
    arrays = _load_arrays(folder, meta, ARRAYS)
    return Dataset(
        robot=str(meta["robot"]),
        robot_config=dict(meta.get("robot_config", {})),
        meta=meta,
        path=folder,
        **arrays,
    )


def read_chunk_logs(path: Path | str) -> list[dict[str, Any]]:
    """The log of every chunk of a dataset folder, in chunk order (checked as on load)."""
    folder = Path(path)
    meta = read_meta(folder) if (folder / "dataset.json").exists() else None
    return [read_chunk_log(chunk.with_suffix(".json")) for chunk, _ in _chunk_files(folder, meta)]
