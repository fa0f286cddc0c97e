"""Model folders: what a trained model is saved as, and the checks on loading.

One folder per model (``models/<robot>/<name>/``) holds

* ``model.json`` — format version, kind, name, robot name and config, the
  :class:`~tmpc.learn.features.ProblemSpec`, the dataset fingerprint, the
  model and training configs, the decision threshold, the metrics, the
  training time, and the SHA-256 of every other file;
* the weights: ``weights.pt`` (PyTorch ``state_dict``) and ``deployed.npz``
  (fused float64 arrays of :mod:`tmpc.learn.export`) for the transformers,
  ``estimator.pkl`` (pickle) for a scikit-learn baseline, ``naive.npz`` for a
  naive predictor; ``scalers.npz`` (the standardisation of θ);
* ``run.json`` — commit, versions, machine (:mod:`tmpc.provenance`).

:func:`read_model_json` refuses a folder whose files do not match their
checksums (a corrupt or partly copied checkpoint), of another format, or of
another robot than the caller expects, with a :class:`CheckpointError` that
says what to do. Pickled estimators execute code when loaded: load only model
folders you (or ``tmpc train``) wrote.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from tmpc.errors import CheckpointError, DataNotFoundError

__all__ = [
    "FORMAT",
    "MODEL_FILE",
    "file_digest",
    "load_arrays",
    "read_model_json",
    "save_arrays",
    "write_model_json",
]

#: Version of the model-folder layout.
FORMAT = 1
MODEL_FILE = "model.json"


def file_digest(path: Path) -> str:
    """SHA-256 of a file (hex)."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_model_json(folder: Path, meta: dict[str, Any], files: list[str]) -> Path:
    """Write ``model.json`` with ``meta`` plus the digests of ``files`` (already written)."""
    content = {
        "format": FORMAT,
        **meta,
        "files": {name: file_digest(folder / name) for name in files},
    }
    path = folder / MODEL_FILE
    path.write_text(json.dumps(content, indent=2, default=_plain) + "\n")
    return path


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def read_model_json(folder: Path | str, robot_name: str | None = None) -> dict[str, Any]:
    """``model.json`` of ``folder``, checked (format, robot, file digests)."""
    folder = Path(folder)
    path = folder / MODEL_FILE
    if not path.exists():
        raise DataNotFoundError(
            f"{folder} is not a model folder (no {MODEL_FILE}); train one with "
            f"`tmpc train --robot ROBOT --model transformer --out {folder.parent}`"
        )
    try:
        meta = json.loads(path.read_text())
        if not isinstance(meta, dict):
            raise ValueError("top level is not a mapping")
    except (ValueError, UnicodeDecodeError) as error:
        raise CheckpointError(
            f"{path} is corrupt ({error}); retrain the model with `tmpc train`"
        ) from error
    if meta.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} has format {meta.get('format')!r}, this tmpc reads format {FORMAT}; "
            "retrain the model with this version's `tmpc train`"
        )
    for key in ("kind", "name", "robot", "spec", "files"):
        if key not in meta:
            raise CheckpointError(f"{path} lacks the field {key!r}; retrain the model")
    if robot_name is not None and meta["robot"] != robot_name:
        raise CheckpointError(
            f"{folder} holds a model of robot {meta['robot']!r}, not {robot_name!r}; "
            f"load models/<protocol>/{robot_name}/<model> (e.g. models/closed_loop/{robot_name}) "
            f"or train one with `tmpc train --robot {robot_name}`"
        )
    for name, expected in dict(meta["files"]).items():
        file = folder / name
        if not file.exists():
            raise CheckpointError(f"{folder} lacks {name} (listed in {MODEL_FILE}); retrain")
        if file_digest(file) != expected:
            raise CheckpointError(
                f"{file} does not match its checksum in {MODEL_FILE}: the file is corrupt or "
                "was replaced; retrain the model (or copy the whole folder again)"
            )
    return meta


def save_arrays(path: Path, arrays: dict[str, Any]) -> None:
    """Write ``arrays`` as an uncompressed ``.npz`` file."""
    np.savez(path, **arrays)


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, or :class:`CheckpointError`."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError, KeyError) as error:
        raise CheckpointError(f"{path} cannot be read ({error}); retrain the model") from error
