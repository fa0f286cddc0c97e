r"""The analytic path of the execution loop (paper Section III-D): any guessed working set.

For a guessed active set :math:`W` of a :class:`~tmpc.qp.parametric.ParametricQP`,
holding the rows of :math:`W` as equalities (the paper's Lemma 2) gives the
exact optimum whenever the guess is right. :class:`AnalyticSolver` computes it
for **any** set, seen in training or not, with the range-space kernel of
:mod:`tmpc.qp.range_space` (compiled, ``range_space_ext.cpp``; its NumPy reference
when the extension is not built): ``P``'s Cholesky
factor, :math:`S = G P^{-1} G^\top` and the affine map θ ↦ the unconstrained
optimum are computed once, and per instance it costs one :math:`|W| \times |W|`
Cholesky solve and a few matrix–vector products. The same compiled call
certifies the answer against the QP at θ at the ``exact`` profile (every row
feasible, stationarity, non-negative multipliers, complementarity, gap) and,
when the guess was wrong, does up to ``max_rounds`` repair rounds (rows with a
negative multiplier leave, violated rows join). :meth:`AnalyticSolver.certified`
returns the answer with its :class:`~tmpc.qp.certificate.Certificate` at the
caller's profile, or the kernel's negative
:class:`~tmpc.qp.range_space.Failure` code: the QP is never built on the
accepted path, and nothing is cached per set (no set "misses").

QPs the kernel does not take (equality rows, or a semidefinite ``P``) are solved
on the built QP by a direct KKT solve of the set (:meth:`AnalyticSolver.solve`,
with one Cholesky of ``P`` computed once, :class:`tmpc.qp.polish.CholeskyKKT`,
where ``P`` is positive definite; no repair), which the caller certifies.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidProblemError
from tmpc.qp.certificate import Certificate, Tolerances, certificate_from_residuals
from tmpc.qp.kkt import solve_kkt
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.polish import CholeskyKKT
from tmpc.qp.program import QP
from tmpc.qp.range_space import (
    MAX_REPAIR_ROUNDS,
    Candidate,
    RangeSpaceData,
    RangeSpaceKernel,
)

__all__ = ["AnalyticSolver"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_PREDICTED = int(Candidate.PREDICTED)


class AnalyticSolver:
    """The certified KKT solve of any guessed working set (see the module docstring).

    Parameters
    ----------
    parametric:
        The robot's parametric QP.
    max_rounds:
        Repair rounds of the kernel after the first solve of the guessed set.
    backend:
        The kernel's backend: ``"auto"`` (compiled when built), ``"compiled"`` or ``"numpy"``.

    Attributes
    ----------
    kernel:
        The :class:`~tmpc.qp.range_space.RangeSpaceKernel` (its buffers are reused by
        every call: one solver per thread), or ``None`` for a QP it does not take
        (equality rows, a semidefinite ``P``): then :meth:`solve` answers instead.
    """

    def __init__(
        self, parametric: ParametricQP, max_rounds: int = MAX_REPAIR_ROUNDS, backend: str = "auto"
    ) -> None:
        self.parametric = parametric
        self.kernel: RangeSpaceKernel | None = None
        self._direct: CholeskyKKT | None = None
        try:
            data = RangeSpaceData.of(parametric)
        except InvalidProblemError:  # equality rows or a semidefinite P: solve() answers
            self._direct = CholeskyKKT.maybe(parametric.P)
        else:  # an unknown or unbuilt backend raises here
            self.kernel = RangeSpaceKernel(data, max_rounds, backend)

    def certified(
        self, theta: ArrayLike, active: BoolArray, tolerances: Tolerances
    ) -> tuple[FloatArray, FloatArray, BoolArray, int, Certificate] | int:
        """``(z, y, working set, repair rounds, certificate)`` for the guess ``active``, or the
        kernel's negative :class:`~tmpc.qp.range_space.Failure` code.

        One compiled call (the kernel's buffers, copied): the solve on ``active``, the
        certificate at the ``exact`` profile and the repair rounds. The returned
        certificate is computed from the same residuals at ``tolerances`` (the
        caller's profile); ``working set`` is the set the answer was solved on
        (``active`` unless a repair round moved it). Needs :attr:`kernel`; an
        ill-shaped or non-finite θ raises :class:`~tmpc.errors.InvalidParameterError`.
        """
        kernel = self.kernel
        if kernel is None:
            raise InvalidProblemError(
                f"{self.parametric.name}: the range-space kernel does not take this QP "
                "(equality rows); use AnalyticSolver.solve on the built QP"
            )
        code = kernel.solve(theta, active, _PREDICTED)
        if code < 0:
            return code
        y = kernel.y.copy()
        values = (kernel.slack.copy(), *(float(v) for v in kernel.native.values))
        certificate = certificate_from_residuals(values, y, tolerances)
        return kernel.z.copy(), y, kernel.active.copy(), code, certificate

    def solve(
        self, theta: ArrayLike, active: BoolArray, qp: QP
    ) -> tuple[FloatArray, FloatArray, FloatArray | None] | None:
        """``(z, y, y_eq)`` of the built QP ``qp`` (at θ) with the rows ``active`` as
        equalities, uncertified, or ``None`` when the rows are dependent.

        For QPs the kernel does not take; no repair. A Cholesky of ``P`` computed
        once, or for a semidefinite ``P`` a factorisation of the KKT matrix
        (:func:`tmpc.qp.kkt.solve_kkt`).
        """
        if self._direct is not None:
            return self._direct.point(qp, np.flatnonzero(active))
        result = solve_kkt(qp, active, raise_errors=False)
        if result.x is None or result.y is None:
            return None
        return result.x, result.y, result.y_eq

    def warm(self, active_sets: Iterable[ArrayLike]) -> int:
        """A no-op kept for compatibility: the kernel needs nothing precomputed per set.

        Returns the number of sets given (every set is solved as it comes).
        """
        return sum(1 for _ in active_sets)
