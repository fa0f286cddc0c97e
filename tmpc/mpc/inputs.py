"""Checks of what a :class:`~tmpc.mpc.linear_mpc.LinearMPC` is built from.

Each check returns the value as a float array (or a tuple of names) and raises
:class:`~tmpc.errors.InvalidProblemError` naming the field when it is malformed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidProblemError

__all__ = ["check_limits", "check_matrix", "check_names"]

FloatArray = NDArray[np.float64]


def check_matrix(
    value: ArrayLike, name: str, shape: tuple[int | None, ...] | None = None
) -> FloatArray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidProblemError(f"{name} is not a numeric array: {error}") from error
    if array.ndim == 0 or (shape is None and array.ndim != 2):
        raise InvalidProblemError(f"{name} must be a matrix, got shape {array.shape}")
    if shape is not None and (
        array.ndim != len(shape)
        or any(w is not None and g != w for g, w in zip(array.shape, shape, strict=True))
    ):
        wanted = tuple("*" if s is None else s for s in shape)
        raise InvalidProblemError(f"{name} has shape {array.shape}, expected {wanted}")
    if not np.all(np.isfinite(array)):
        raise InvalidProblemError(f"{name} has NaN or infinite entries")
    return array


def check_limits(value: ArrayLike | None, name: str, size: int) -> FloatArray | None:
    if value is None:
        return None
    array = np.array(value, dtype=float)
    if array.ndim == 0:
        array = np.full(size, float(array))
    if array.shape != (size,):
        raise InvalidProblemError(f"{name} has shape {array.shape}, expected ({size},)")
    if np.any(np.isnan(array)):
        raise InvalidProblemError(f"{name} has NaN entries; use ±inf for no limit")
    return array


def check_names(
    value: tuple[str, ...] | None, name: str, prefix: str, size: int
) -> tuple[str, ...]:
    if value is None:
        return tuple(f"{prefix}[{i}]" for i in range(size))
    names = tuple(str(v) for v in value)
    if len(names) != size:
        raise InvalidProblemError(f"{name} has {len(names)} entries, expected {size}")
    return names
