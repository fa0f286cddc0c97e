"""qpbenchmark's MPC test set (62 problems), read from the reference data.

The files live in ``<data_dir>/mpc_qpbenchmark/*.npz`` (see its
PROVENANCE.md); they are ``qpsolvers.Problem.save`` archives with keys
``P, q, G, h, A, b, lb, ub`` (absent ones stored as ``None``). tmpc turns
finite box bounds into one-sided rows appended after ``G``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.config import data_dir, reference_file
from tmpc.errors import DataNotFoundError, InvalidProblemError

__all__ = ["FAMILIES", "load_problem", "load_problem_arrays", "problem_names"]

#: Problem families of the MPC test set and their sizes (n, inequalities, equalities).
FAMILIES = {"WHLIPBAL": 30, "LIPMWALK": 30, "QUADCMPC": 2}
SUBDIR = "mpc_qpbenchmark"

Arrays = tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64] | None,
    NDArray[np.float64] | None,
]


def problem_names(directory: Path | str | None = None) -> list[str]:
    """Names of the test set's problems in natural order (``LIPMWALK0``, ``LIPMWALK1``, …)."""
    folder = Path(directory) if directory is not None else data_dir() / SUBDIR
    if not folder.is_dir():
        reference_file(SUBDIR, directory=folder.parent)  # raises with the explanation
    names = [p.stem for p in folder.glob("*.npz")]
    if not names:
        raise DataNotFoundError(f"{folder} holds no .npz problems of qpbenchmark's MPC test set")

    def natural(name: str) -> tuple[str, int]:
        match = re.fullmatch(r"([A-Z]+)(\d+)", name)
        return (match.group(1), int(match.group(2))) if match else (name, -1)

    return sorted(names, key=natural)


def load_problem_arrays(path_or_problem: Any) -> Arrays:
    """``(P, q, G, h, A, b)`` of a qpbenchmark problem, bounds turned into rows."""
    if isinstance(path_or_problem, str | Path):
        path = Path(path_or_problem)
        if not path.exists():
            raise DataNotFoundError(f"problem file {path} not found")
        with np.load(path, allow_pickle=True) as archive:
            raw = {key: archive[key] for key in archive.files}
        values = {
            k: (None if v.dtype == object and v.shape == () and v.item() is None else v)
            for k, v in raw.items()
        }
    else:  # a qpsolvers.Problem or anything with the same attributes
        values = {
            k: getattr(path_or_problem, k, None) for k in ["P", "q", "G", "h", "A", "b", "lb", "ub"]
        }
    try:
        P = _dense(values["P"])
        q = np.asarray(values["q"], dtype=float)
    except KeyError as error:
        raise InvalidProblemError(f"problem has no {error} entry") from error
    n = q.size
    G = _dense(values.get("G")) if values.get("G") is not None else np.zeros((0, n))
    h = np.asarray(values["h"], dtype=float) if values.get("h") is not None else np.zeros(0)
    extra_rows, extra_h = [], []
    eye = np.eye(n)
    for key, sign in (("ub", 1.0), ("lb", -1.0)):
        bound = values.get(key)
        if bound is None:
            continue
        bound = np.asarray(bound, dtype=float)
        finite = np.isfinite(bound)
        extra_rows.append(sign * eye[finite])
        extra_h.append(sign * bound[finite])
    if extra_rows:
        G = np.vstack([G, *extra_rows])
        h = np.concatenate([h, *extra_h])
    A = _dense(values["A"]) if values.get("A") is not None else None
    b = np.asarray(values["b"], dtype=float) if values.get("b") is not None else None
    return P, q, G, h, A, b


def load_problem(name: str, directory: Path | str | None = None) -> Any:
    """The named problem as a :class:`tmpc.qp.program.QP`."""
    from tmpc.qp.program import QP

    folder = Path(directory) if directory is not None else data_dir() / SUBDIR
    path = folder / f"{name}.npz"
    if not path.exists():
        known = ", ".join(problem_names(folder)[:5])
        raise DataNotFoundError(f"{path} not found (problems there include {known}, ...)")
    P, q, G, h, A, b = load_problem_arrays(path)
    return QP(0.5 * (P + P.T), q, G, h, A, b)


def _dense(value: Any) -> NDArray[np.float64]:
    if hasattr(value, "toarray"):
        value = value.toarray()
    return np.asarray(value, dtype=float)
