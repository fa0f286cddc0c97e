"""The interface between learned models and the execution loop.

A :class:`Predictor` maps a parameter θ to a probability per inequality row
that it is active at the optimum, and optionally to a warm start z for the
decision vector. :class:`tmpc.control.loop.TransformerMPC` only sees this
interface, so the transformer, every baseline, the oracle and "keep all" are
interchangeable.

``predict_active`` applies the predictor's decision threshold (chosen on the
validation split for a target coverage by the trainer); the pipeline keeps
the rows it returns.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError

__all__ = ["AllInactivePredictor", "KeepAllPredictor", "OraclePredictor", "Predictor"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Predictor(ABC):
    """Active-row probabilities and a warm start from θ.

    Attributes
    ----------
    name:
        Short name (``"transformer"``, ``"mlp"``, ``"oracle"``, ...).
    n_params:
        Dimension ``d`` of θ.
    n_rows:
        Number ``m`` of inequality rows of the robot's QP.
    threshold:
        Probability at or above which a row is predicted active.
    """

    name: str
    n_params: int
    n_rows: int
    threshold: float = 0.5

    def check_theta(self, theta: ArrayLike) -> FloatArray:
        """θ as a finite float array of shape ``(d,)`` or ``(k, d)``, or a clear error."""
        array = np.asarray(theta, dtype=float)
        if array.ndim not in (1, 2) or array.shape[-1] != self.n_params:
            raise InvalidParameterError(
                f"{self.name}: θ has shape {array.shape}, expected ({self.n_params},) "
                f"or (k, {self.n_params})"
            )
        if not np.all(np.isfinite(array)):
            raise InvalidParameterError(f"{self.name}: θ has NaN or infinite entries")
        return array

    @abstractmethod
    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        """``(probabilities (m,), warm start (n,) or None)`` for one θ of shape ``(d,)``."""

    def predict_batch(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        """``(probabilities (k, m), warm starts (k, n) or None)`` for θ of shape ``(k, d)``.

        The default loops over :meth:`predict`; models override it with a
        vectorised forward.
        """
        theta = np.atleast_2d(self.check_theta(theta))
        outputs = [self.predict(row) for row in theta]
        probabilities = np.stack([p for p, _ in outputs])
        starts = [z for _, z in outputs]
        if any(z is None for z in starts):
            return probabilities, None
        return probabilities, np.stack(starts)  # type: ignore[arg-type]

    def predict_active(self, theta: ArrayLike) -> tuple[BoolArray, FloatArray | None]:
        """``(active mask (m,), warm start)``: :meth:`predict` with the threshold applied."""
        probabilities, start = self.predict(theta)
        return probabilities >= self.threshold, start


class _FixedPredictor(Predictor):
    """The same :attr:`probability` for every row whatever θ, and no warm start."""

    probability: float

    def __init__(self, n_params: int, n_rows: int) -> None:
        self.n_params = n_params
        self.n_rows = n_rows
        self._probabilities = np.full(n_rows, self.probability)

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        self.check_theta(theta)
        return self._probabilities, None


class KeepAllPredictor(_FixedPredictor):
    """Predicts every row active: the reduced QP is the full QP (a sanity bound)."""

    name = "keep_all"
    probability = 1.0


class AllInactivePredictor(_FixedPredictor):
    """Predicts no row active: the reduced QP is unconstrained (a naive baseline)."""

    name = "all_inactive"
    probability = 0.0


class OraclePredictor(Predictor):
    """The true active set (and optionally z*) of known instances: the best any model can do.

    Parameters
    ----------
    thetas:
        ``(k, d)`` parameters of the known instances (e.g. a dataset's test split).
    active:
        ``(k, m)`` their true active masks.
    solutions:
        ``(k, n)`` their optimal z*, returned as the warm start when given.

    θ is looked up by its exact bytes; an unknown θ raises
    :class:`~tmpc.errors.InvalidParameterError` (the oracle only knows the
    instances it was given).
    """

    def __init__(
        self,
        thetas: ArrayLike,
        active: ArrayLike,
        solutions: ArrayLike | None = None,
    ) -> None:
        thetas = np.asarray(thetas, dtype=float)
        active = np.asarray(active, dtype=bool)
        self.name = "oracle"
        self.n_params = thetas.shape[1]
        self.n_rows = active.shape[1]
        z = None if solutions is None else np.asarray(solutions, dtype=float)
        self._table: Mapping[bytes, tuple[FloatArray, FloatArray | None]] = {
            np.ascontiguousarray(theta).tobytes(): (
                active[i].astype(float),
                None if z is None else z[i],
            )
            for i, theta in enumerate(thetas)
        }

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        key = np.ascontiguousarray(self.check_theta(theta), dtype=float).tobytes()
        try:
            return self._table[key]
        except KeyError:
            raise InvalidParameterError(
                "oracle: this θ is not one of the instances the oracle was built from"
            ) from None
