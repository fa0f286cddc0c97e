r"""The analytic path of the execution loop (paper Section III-D), with cached solution maps.

For a fixed active set 𝒜 of a :class:`~tmpc.qp.parametric.ParametricQP`, the solution of
the equality-constrained QP (the active rows held as equalities, the paper's
Lemma 2) is affine in θ,

.. math::

    z(θ) = Kθ + k, \qquad y_𝒜(θ) = Lθ + l, \qquad y_\text{eq}(θ) = L_\text{eq}θ + l_\text{eq},

computed once per set by :func:`tmpc.qp.kkt.affine_kkt_map` (one
factorisation of the KKT system, no inverse). :class:`AnalyticSolver` keeps
the maps of recently used sets in an LRU cache — as MLOPT keeps its
"strategies" — so that for a set seen before, the analytic answer is one
matrix–vector product. Whether the guessed set was right is *not* decided
here: the pipeline certifies the answer against the original QP (feasible
inactive rows, non-negative multipliers) and falls back otherwise.
:meth:`AnalyticSolver.certified` does map, QP vectors and the certificate's
KKT residuals in one compiled call (``tmpc.qp._kernels.affine_kkt``): a cached
set then costs one matrix–vector product and the certificate, without
building the QP first.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError, KKTError
from tmpc.qp.certificate import Certificate, Tolerances, certificate_from_residuals
from tmpc.qp.kernels import compiled
from tmpc.qp.kkt import affine_kkt_map
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.polish import CholeskyKKT
from tmpc.qp.program import QP

__all__ = ["AnalyticSolver", "StackedMap"]

FloatArray = NDArray[np.float64]


class StackedMap:
    """``[z; y_𝒜; y_eq] = M θ + c`` for one active set, as a single product.

    Attributes
    ----------
    rows:
        Indices of the active rows (where ``y_𝒜`` goes in the full dual vector).
    n, m, p:
        Sizes of z, of the full inequality dual, of the equality dual.
    """

    def __init__(self, parametric: ParametricQP, active: NDArray[np.bool_]) -> None:
        affine = affine_kkt_map(parametric, active)
        self.rows = np.flatnonzero(active)
        self.n, self.m, self.p = parametric.n, parametric.m, parametric.p
        self.matrix = np.ascontiguousarray(np.vstack([affine.K, affine.L, affine.L_eq]))
        self.offset = np.concatenate([affine.k, affine.l, affine.l_eq])
        #: ``[z; y_𝒜; q; h] = fused_matrix θ + fused_offset`` (no equality rows only): the
        #: answer and the QP's vectors in one product, for :meth:`AnalyticSolver.certified`.
        self.fused: tuple[FloatArray, FloatArray] | None = None
        if self.p == 0:
            self.fused = (
                np.ascontiguousarray(np.vstack([affine.K, affine.L, parametric.q_theta,
                                                parametric.h_theta])),
                np.concatenate([affine.k, affine.l, parametric.q0, parametric.h0]),
            )  # fmt: skip

    def evaluate(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """``(z, y, y_eq)`` at θ, ``y`` zero outside the active rows."""
        stacked = self.matrix @ theta + self.offset
        n, k = self.n, self.rows.size
        y = np.zeros(self.m)
        y[self.rows] = stacked[n : n + k]
        return stacked[:n], y, (stacked[n + k :] if self.p else None)


class AnalyticSolver:
    """Analytic answers for guessed active sets, with an LRU cache of their solution maps.

    Like MLOPT's "strategies", the analytic path is worth trying only for an
    active set seen before: its affine map then makes the answer one
    matrix–vector product. A set is admitted to the cache by :meth:`warm`
    (e.g. the most frequent sets of the training data) or, optionally, when it
    has been predicted ``promote_after`` times; for any other set :meth:`solve` returns
    ``None`` at once (the pipeline goes on with the reduced QP), unless
    ``solve_unseen`` asks for a direct KKT solve (a Cholesky of ``P`` computed
    once, :class:`tmpc.qp.polish.CholeskyKKT`).

    Parameters
    ----------
    parametric:
        The robot's parametric QP.
    cache_size:
        Number of active sets whose maps are kept (0 disables caching).
    promote_after:
        Predictions of a set before its map is built (``None``: never; only
        :meth:`warm` admits sets — what the benchmarks use, so that timing
        repetitions of one instance do not build maps).
    solve_unseen:
        Solve sets without a map directly instead of declining them.
    """

    def __init__(
        self,
        parametric: ParametricQP,
        cache_size: int = 512,
        promote_after: int | None = None,
        solve_unseen: bool = False,
    ) -> None:
        self.parametric = parametric
        self.cache_size = cache_size
        self.promote_after = promote_after
        self.solve_unseen = solve_unseen
        self._maps: OrderedDict[bytes, StackedMap | None] = OrderedDict()
        self._seen: dict[bytes, int] = {}
        self._direct = CholeskyKKT.maybe(parametric.P)
        self.hits = 0
        self.misses = 0

    def _build(self, key: bytes, active: NDArray[np.bool_]) -> StackedMap | None:
        try:
            stacked: StackedMap | None = StackedMap(self.parametric, active)
        except KKTError:  # dependent active rows: this guess has no analytic answer
            stacked = None
        if self.cache_size:
            self._maps[key] = stacked
            if len(self._maps) > self.cache_size:
                self._maps.popitem(last=False)
        return stacked

    def solve(
        self, theta: ArrayLike, active: NDArray[np.bool_], qp: QP | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray | None] | None:
        """``(z, y, y_eq)`` with the rows ``active`` as equalities, or ``None``.

        ``None`` when the set's KKT system is singular, or when the set has no
        map yet and is not solved directly (see the class docstring); ``qp``,
        the instance at θ, is needed for a direct solve.
        """
        key = np.packbits(active).tobytes()
        theta = np.asarray(theta, dtype=float)
        if key in self._maps:
            self.hits += 1
            self._maps.move_to_end(key)
            stacked = self._maps[key]
            return None if stacked is None else stacked.evaluate(theta)
        self.misses += 1
        seen = self._seen[key] = self._seen.get(key, 0) + 1
        if self.promote_after is not None and seen >= self.promote_after and self.cache_size:
            stacked = self._build(key, active)
            return None if stacked is None else stacked.evaluate(theta)
        if self.solve_unseen and qp is not None and self._direct is not None:
            return self._direct.point(qp, np.flatnonzero(active))
        return None

    def certified(
        self, theta: FloatArray, active: NDArray[np.bool_], tolerances: Tolerances
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, Certificate] | None:
        """``(z, y, q(θ), h(θ), certificate)`` for a cached set in one compiled call, or ``None``.

        The compiled kernel evaluates the set's map together with ``q(θ)`` and
        ``h(θ)`` and the KKT residuals of the answer for the QP at θ — the
        numbers :func:`tmpc.qp.certificate.certify` would compute, without
        building the QP first. ``None`` (then use :meth:`solve` on the
        instantiated QP) when the set has no map, its KKT system was singular,
        the QP has equality rows, or the kernels are not built.
        """
        kernels = compiled()
        key = np.packbits(active).tobytes()
        stacked = self._maps.get(key)
        if kernels is None or stacked is None or stacked.fused is None:
            return None
        self.hits += 1
        self._maps.move_to_end(key)
        parametric = self.parametric
        matrix, offset = stacked.fused
        try:
            z, y, q, h, values = kernels.affine_kkt(
                matrix, offset, theta, stacked.rows, parametric.P, parametric.G, parametric.n
            )
        except ValueError as error:  # NaN/inf θ or a non-finite answer
            raise InvalidParameterError(f"analytic path: {error}") from None
        return z, y, q, h, certificate_from_residuals(values, y, tolerances)

    def warm(self, active_sets: Iterable[ArrayLike]) -> int:
        """Precompute the maps of ``active_sets`` (e.g. the most frequent in training data).

        Returns the number of sets whose map could be built.
        """
        built = 0
        for active in active_sets:
            mask = np.asarray(active, dtype=bool)
            built += self._build(np.packbits(mask).tobytes(), mask) is not None
        self.hits = self.misses = 0
        return built
