r"""What every model reads: the problem's structure and standardised θ.

A :class:`ProblemSpec` is the part of a robot a model needs and a checkpoint
stores, so that a trained model loads without building the robot:

* the dimension ``d`` of θ, the number ``m`` of inequality rows and ``n`` of
  decision variables;
* the **tokens** of θ (``robot.layout.tokens``): a partition of θ's indices
  into groups that mean one thing each (the initial position, one joint's
  ``(q_j, v_j)``, one reference step, ...); attention models see one token per
  group;
* the **rows** (``robot.qp.rows``): the MPC stage, the limited quantity and
  the side of every one-sided row ``G_i z <= h_i``.

:func:`unconstrained_maps` gives the affine maps θ ↦ z_u(θ) (the optimum
without inequality rows) and θ ↦ s(θ) = h(θ) - G z_u(θ) (each row's slack
there): the transformers add a learned multiple of them to their outputs
(:mod:`tmpc.learn.transformer`).

A :class:`Standardizer` maps θ to ``(θ - μ) / σ`` with μ, σ fitted on the
training split (σ = 1 for entries that are constant in training), the same
for every model, baselines included.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import CheckpointError, ConfigError, InvalidParameterError

__all__ = ["AffineMap", "ProblemSpec", "Standardizer", "standardized_map", "unconstrained_maps"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class ProblemSpec:
    """The structure of one robot's parametric QP, as the models see it.

    Attributes
    ----------
    robot:
        Robot name (``"upkie"``, ``"crazyflie"``, ``"atlas"``, or a test name).
    n_params:
        Dimension ``d`` of θ.
    n_decision:
        Dimension ``n`` of the decision vector z.
    tokens:
        ``(name, indices)`` per token: a partition of ``range(d)``.
    row_stage:
        ``(m,)`` MPC stage of each inequality row (``-1``: no stage).
    row_quantity:
        ``m`` names of the limited quantity per row (``"u[2]"``, ...).
    row_side:
        ``(m,)`` ``+1`` upper side, ``-1`` lower side, ``0`` unpaired row.
    """

    robot: str
    n_params: int
    n_decision: int
    tokens: tuple[tuple[str, tuple[int, ...]], ...]
    row_stage: IntArray
    row_quantity: tuple[str, ...]
    row_side: IntArray

    def __post_init__(self) -> None:
        covered = sorted(i for _, indices in self.tokens for i in indices)
        if covered != list(range(self.n_params)):
            raise ConfigError(
                f"{self.robot}: the tokens must partition the {self.n_params} indices of θ "
                "(every index in exactly one token)"
            )
        object.__setattr__(self, "row_stage", np.asarray(self.row_stage, dtype=np.int64))
        object.__setattr__(self, "row_side", np.asarray(self.row_side, dtype=np.int64))
        m = len(self.row_quantity)
        if self.row_stage.shape != (m,) or self.row_side.shape != (m,):
            raise ConfigError(f"{self.robot}: row_stage/row_side need one entry per row ({m})")

    @property
    def n_rows(self) -> int:
        """Number ``m`` of inequality rows."""
        return len(self.row_quantity)

    @property
    def n_tokens(self) -> int:
        """Number ``T`` of tokens."""
        return len(self.tokens)

    @property
    def token_width(self) -> int:
        """Largest token size ``L`` (tokens are zero-padded to it)."""
        return max(len(indices) for _, indices in self.tokens)

    def token_index(self) -> IntArray:
        """``(T, L)`` θ index of each token slot, ``d`` (a zero column) for padding."""
        index = np.full((self.n_tokens, self.token_width), self.n_params, dtype=np.int64)
        for t, (_, indices) in enumerate(self.tokens):
            index[t, : len(indices)] = indices
        return index

    def quantity_ids(self) -> tuple[IntArray, tuple[str, ...]]:
        """``(ids (m,), names)``: each row's quantity as an integer, in first-seen order."""
        names: dict[str, int] = {}
        ids = np.array([names.setdefault(q, len(names)) for q in self.row_quantity])
        return ids.astype(np.int64), tuple(names)

    @classmethod
    def from_robot(cls, robot: Any) -> ProblemSpec:
        """The spec of a :class:`tmpc.robots.base.Robot` (its ``qp`` and ``layout``)."""
        return cls.from_qp(robot.name, robot.qp, robot.layout.tokens)

    @classmethod
    def from_qp(
        cls, robot: str, qp: Any, tokens: tuple[tuple[str, tuple[int, ...]], ...] | None = None
    ) -> ProblemSpec:
        """The spec of a :class:`~tmpc.qp.parametric.ParametricQP` (a token per θ entry if None)."""
        if tokens is None:
            tokens = tuple((f"theta[{i}]", (i,)) for i in range(qp.n_params))
        tokens = tuple((str(name), tuple(int(i) for i in idx)) for name, idx in tokens)
        return cls(
            robot=robot,
            n_params=int(qp.n_params),
            n_decision=int(qp.n),
            tokens=tokens,
            row_stage=qp.rows.stage,
            row_quantity=tuple(qp.rows.quantity),
            row_side=qp.rows.side,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``model.json``."""
        return {
            "robot": self.robot,
            "n_params": self.n_params,
            "n_decision": self.n_decision,
            "tokens": [[name, list(indices)] for name, indices in self.tokens],
            "row_stage": self.row_stage.tolist(),
            "row_quantity": list(self.row_quantity),
            "row_side": self.row_side.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ProblemSpec:
        """Inverse of :meth:`to_dict`; :class:`CheckpointError` when malformed."""
        try:
            return cls(
                robot=str(data["robot"]),
                n_params=int(data["n_params"]),
                n_decision=int(data["n_decision"]),
                tokens=tuple((str(n), tuple(int(i) for i in idx)) for n, idx in data["tokens"]),
                row_stage=np.asarray(data["row_stage"], dtype=np.int64),
                row_quantity=tuple(str(q) for q in data["row_quantity"]),
                row_side=np.asarray(data["row_side"], dtype=np.int64),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise CheckpointError(
                f"the problem description in the checkpoint is malformed ({error!r}); "
                "retrain the model with `tmpc train`"
            ) from error

    def check_theta(self, theta: ArrayLike, who: str = "model") -> FloatArray:
        """θ as a finite ``(k, d)`` array, or :class:`InvalidParameterError`."""
        try:
            array = np.asarray(theta, dtype=float)
        except (TypeError, ValueError) as error:
            raise InvalidParameterError(
                f"{who} ({self.robot}): θ is not numeric: {error}"
            ) from error
        if array.ndim not in (1, 2) or array.shape[-1] != self.n_params:
            raise InvalidParameterError(
                f"{who} ({self.robot}): θ has shape {array.shape}, expected "
                f"({self.n_params},) or (k, {self.n_params})"
            )
        if not np.all(np.isfinite(array)):
            raise InvalidParameterError(
                f"{who} ({self.robot}): θ has NaN or infinite entries; an MPC parameter "
                "(state, reference) must be finite"
            )
        return np.atleast_2d(array)


@dataclass(frozen=True, eq=False)
class Standardizer:
    """Affine map ``x ↦ (x - mean) / scale`` fitted on training data.

    Attributes
    ----------
    mean:
        ``(k,)`` training mean per column.
    scale:
        ``(k,)`` training standard deviation per column (1 where it is 0).
    """

    mean: FloatArray
    scale: FloatArray

    @classmethod
    def fit(cls, x: ArrayLike) -> Standardizer:
        """Mean and standard deviation per column of ``x`` (``(N, k)``, N >= 1)."""
        x = np.asarray(x, dtype=float)
        mean = x.mean(axis=0)
        scale = x.std(axis=0)
        scale = np.where(scale > 1e-12 * np.maximum(np.abs(mean), 1.0), scale, 1.0)
        return cls(mean, scale)

    def transform(self, x: ArrayLike) -> FloatArray:
        """``(x - mean) / scale``."""
        return (np.asarray(x, dtype=float) - self.mean) / self.scale

    def inverse(self, x: ArrayLike) -> FloatArray:
        """``x * scale + mean``."""
        return np.asarray(x, dtype=float) * self.scale + self.mean

    def to_arrays(self, prefix: str) -> dict[str, FloatArray]:
        """Arrays to store (``<prefix>_mean``, ``<prefix>_scale``)."""
        return {f"{prefix}_mean": self.mean, f"{prefix}_scale": self.scale}

    @classmethod
    def from_arrays(cls, arrays: Any, prefix: str) -> Standardizer:
        """Inverse of :meth:`to_arrays`."""
        return cls(
            np.asarray(arrays[f"{prefix}_mean"], dtype=float),
            np.asarray(arrays[f"{prefix}_scale"], dtype=float),
        )


@dataclass(frozen=True, eq=False)
class AffineMap:
    """``θ ↦ matrix @ θ + offset``.

    Attributes
    ----------
    matrix:
        ``(k, d)``.
    offset:
        ``(k,)``.
    """

    matrix: FloatArray
    offset: FloatArray

    def __call__(self, theta: ArrayLike) -> FloatArray:
        """The map applied to θ ``(d,)`` or each row of ``(N, d)``."""
        return np.asarray(theta, dtype=float) @ self.matrix.T + self.offset


def unconstrained_maps(qp: Any) -> tuple[AffineMap, AffineMap]:
    r"""``(z_u, s)``: the optimum without inequality rows and each row's slack there.

    For the :class:`~tmpc.qp.parametric.ParametricQP` ``min ½zᵀPz + q(θ)ᵀz`` s.t.
    ``A z = b(θ)``, ``z_u(θ)`` solves the KKT system
    ``[P Aᵀ; A 0] [z; λ] = [-q(θ); b(θ)]`` (least squares when it is
    singular), an affine function of θ; ``s(θ) = h(θ) - G z_u(θ)`` is negative
    exactly for the rows the unconstrained optimum violates.
    """
    n, d = qp.n, qp.n_params
    if qp.A is None:
        kkt = qp.P
        rhs0, rhs_theta = -qp.q0, -qp.q_theta
    else:
        p = qp.A.shape[0]
        kkt = np.block([[qp.P, qp.A.T], [qp.A, np.zeros((p, p))]])
        rhs0 = np.concatenate([-qp.q0, qp.b0])
        rhs_theta = np.vstack([-qp.q_theta, qp.b_theta])
    rhs = np.column_stack([rhs0, rhs_theta])
    try:
        solution = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    z_offset, z_matrix = solution[:n, 0], solution[:n, 1 : d + 1]
    z_map = AffineMap(z_matrix, z_offset)
    slack = AffineMap(qp.h_theta - qp.G @ z_matrix, qp.h0 - qp.G @ z_offset)
    return z_map, slack


def standardized_map(
    raw: AffineMap, theta_scaler: Standardizer, train_theta: ArrayLike
) -> AffineMap:
    """``raw`` rewritten to act on standardised θ, with its outputs standardised on training θ."""
    outputs = Standardizer.fit(raw(train_theta))
    matrix = raw.matrix * theta_scaler.scale / outputs.scale[:, None]
    offset = (raw.matrix @ theta_scaler.mean + raw.offset - outputs.mean) / outputs.scale
    return AffineMap(matrix, offset)
