"""CasADi callbacks that let IPOPT evaluate the merged constraint with PyTorch.

IPOPT needs, per iterate, the constraint values, their Jacobian and the Hessian
of the Lagrangian. For the merged rows these come from one
:class:`~tmpc.nmpc.obstacles.lse.LSEEvaluator` (batched over all stages and
obstacles, on the CPU or a CUDA device) through three callbacks:

* :class:`MergedValue` ``P (2N) -> LSE (N)``, differentiable (its Jacobian is
  :class:`MergedGradient`), so that CasADi can build the first-order functions
  it wants for the Lagrangian gradient;
* :class:`MergedGradient` ``P -> ∇LSE (2N)``, the nonzeros of the block-row
  Jacobian;
* :class:`MergedHessian` ``(P, λ) -> λ_k ∇²LSE_k (4N)``, the nonzeros of the
  block-diagonal Hessian term.

:mod:`tmpc.nmpc.nlp` hands IPOPT its own ``jac_g`` and ``hess_lag`` functions
built from these, so no second derivative is taken through a callback. The
positions vector is stage-major: ``P = (p_1x, p_1y, …, p_Nx, p_Ny)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import casadi
import numpy as np

from tmpc.nmpc.obstacles.lse import LSEEvaluator

__all__ = [
    "MergedGradient",
    "MergedHessian",
    "MergedValue",
    "stage_block_hessian",
    "stage_block_jacobian",
]


def stage_block_jacobian(horizon: int, n_columns: int, stride: int) -> casadi.Sparsity:
    """``N × n_columns`` pattern: row k has columns ``stride·k`` and ``stride·k + 1``.

    Its nonzeros, column-major, are in the order of a stage-major gradient
    ``(∂_x, ∂_y)`` per stage.
    """
    rows = [k for k in range(horizon) for _ in range(2)]
    cols = [stride * k + i for k in range(horizon) for i in range(2)]
    return casadi.Sparsity.triplet(horizon, n_columns, rows, cols)


def stage_block_hessian(horizon: int, n_columns: int, stride: int) -> casadi.Sparsity:
    """``n × n`` pattern of N 2 × 2 blocks on the diagonal at ``stride·k``.

    Nonzeros, column-major, are ``H[k, i, j]`` ordered by (k, j, i).
    """
    rows, cols = [], []
    for k in range(horizon):
        for j in range(2):
            for i in range(2):
                rows.append(stride * k + i)
                cols.append(stride * k + j)
    return casadi.Sparsity.triplet(n_columns, n_columns, rows, cols)


class _EvaluatorCallback(casadi.Callback):
    """A callback on ``evaluator`` with dense inputs and one dense output, sized per stage."""

    #: Length of each input, then of the output, in multiples of the horizon N.
    input_sizes: ClassVar[tuple[int, ...]] = (2,)
    output_size: ClassVar[int] = 1

    def __init__(self, name: str, evaluator: LSEEvaluator, horizon: int) -> None:
        casadi.Callback.__init__(self)
        self.evaluator = evaluator
        self.horizon = horizon
        self._children: list[Any] = []  # keep derivative callbacks alive
        self.construct(name, {})

    def get_n_in(self) -> int:
        return len(self.input_sizes)

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> casadi.Sparsity:
        return casadi.Sparsity.dense(self.input_sizes[i] * self.horizon, 1)

    def get_sparsity_out(self, i: int) -> casadi.Sparsity:
        return casadi.Sparsity.dense(self.output_size * self.horizon, 1)

    def _positions(self, arg: Any) -> np.ndarray:
        return np.asarray(arg, dtype=float).reshape(self.horizon, 2)


class MergedGradient(_EvaluatorCallback):
    """``P (2N) -> ∇_P LSE`` nonzeros ``(2N,)``, stage-major."""

    output_size = 2

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        return [self.evaluator.gradient(self._positions(arg[0])).ravel()]


class MergedValue(_EvaluatorCallback):
    """``P (2N) -> (LSE_β(g_{1,·}), …, LSE_β(g_{N,·}))``, with a Jacobian."""

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        return [self.evaluator.value(self._positions(arg[0]))]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(
        self, name: str, inames: Sequence[str], onames: Sequence[str], opts: Mapping[str, Any]
    ) -> casadi.Function:
        gradient = MergedGradient(f"{name}_gradient", self.evaluator, self.horizon)
        self._children.append(gradient)
        n = self.horizon
        positions = casadi.MX.sym("P", 2 * n)
        nominal = casadi.MX.sym("out", n)
        pattern = stage_block_jacobian(n, 2 * n, 2)
        jac = casadi.sparsity_cast(gradient(positions), pattern)
        return casadi.Function(name, [positions, nominal], [jac], inames, onames, opts)


class MergedHessian(_EvaluatorCallback):
    """``(P (2N), λ (N)) -> λ_k ∇²LSE_k`` nonzeros ``(4N,)`` in block order (k, j, i)."""

    input_sizes = (2, 1)
    output_size = 4

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        weights = np.asarray(arg[1], dtype=float).ravel()
        hess = self.evaluator.hessian(self._positions(arg[0]), weights)
        return [hess.transpose(0, 2, 1).ravel()]
