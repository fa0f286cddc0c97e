r"""Optimality certificates of QP solutions: the KKT conditions, checked.

For the QP :math:`\min \tfrac12 z^\top P z + q^\top z` s.t. ``G z <= h``,
``A z = b`` a pair (x, y, y_eq) is optimal when

* primal feasibility: ``max(G x - h, 0)`` and ``|A x - b|`` vanish,
* stationarity: ``P x + q + Gᵀ y + Aᵀ y_eq = 0``,
* dual feasibility: ``y >= 0``,
* complementarity: ``y_i (h_i - G_i x) = 0`` for every row,
* zero duality gap: ``xᵀPx + qᵀx + hᵀy + bᵀy_eq = 0`` (primal minus dual objective).

Each residual is compared with an absolute tolerance plus a relative one
scaled by the size of the data it is made of (as OSQP and qpbenchmark do),
so that a certificate means the same for well- and badly-scaled problems.
A solver's status flag is never trusted alone: :func:`certify` is the check.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import ConfigError, InvalidProblemError
from tmpc.qp.kernels import compiled
from tmpc.qp.program import real_array

if TYPE_CHECKING:
    from tmpc.qp.program import QP

__all__ = [
    "PROFILES",
    "Certificate",
    "Tolerances",
    "certificate_from_residuals",
    "certify",
    "resolve_tolerances",
]

#: The fields of :class:`Tolerances`.
_TOLERANCE_FIELDS = ("primal", "dual", "gap", "relative", "active", "strong")


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of a certificate; all residuals are infinity norms.

    Attributes
    ----------
    primal:
        Absolute bound on constraint violation, in the units of ``h`` and ``b``.
    dual:
        Absolute bound on the stationarity residual and on negative duals, in
        the units of ``q``.
    gap:
        Absolute bound on the duality gap and on each ``|y_i s_i|``, in the
        units of the objective.
    relative:
        Relative part added to each bound, times the largest term the residual
        is made of (``|h|``, ``|Px|``, ``|q|``, ``|Gᵀy|``, ``|objective|``).
    active:
        A row is *active* when its slack ``h_i - G_i x`` is at most this
        (the paper's definition: the constraint holds with equality).
    strong:
        An active row is *strongly active* when its dual exceeds this.
    """

    primal: float = 1e-6
    dual: float = 1e-6
    gap: float = 1e-6
    relative: float = 1e-6
    active: float = 1e-6
    strong: float = 1e-6

    def __post_init__(self) -> None:
        for name in _TOLERANCE_FIELDS:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise InvalidProblemError(
                    f"Tolerances.{name} must be a finite number >= 0, got {value!r}"
                )


#: Named tolerance profiles. Each bound is an absolute floor plus ``relative`` times the
#: size of the data the residual is made of, so a relative term only matters for large
#: data: with ``default``, data of size 1e3 doubles the 1e-6 floor and data of size 1e5
#: (Crazyflie's ``|Gᵀy|``) allows 1e-4, never 1e-1.
#:
#: ``exact``
#:     The bar of an answer returned as optimal: 1e-9 floors on feasibility,
#:     stationarity and dual sign, which an exact vertex (a KKT solve on its active set)
#:     meets to rounding and an ε-optimal interior-point answer does not.
#:     Complementarity and the gap keep the 1e-6 floor: they are products of duals and
#:     slacks, and a row priced at |y_i| = 1e3 that holds to 1e-10 (an active-set
#:     method's own tolerance) already gives |y_i s_i| = 1e-7.
#:     :func:`tmpc.solvers.solve` and the execution loop return only vertices that hold
#:     at ``exact``.
#: ``high``
#:     Tight certification of a backend's own answer (1e-9 floors).
#: ``default``
#:     What a backend's answer must meet to be taken up at all (1e-6 floors); datasets,
#:     the solvers' ``certify_tolerances`` and the execution loop use it.
#: ``low``
#:     A loose screen (1e-4 floors), e.g. for regularised backends before polishing.
#: ``nlp``
#:     For the NMPC's IPOPT answers (:mod:`tmpc.nmpc.verify`), which are ε-optimal by
#:     nature: 1e-6 floors and 1e-6 relative terms. No QP answer is certified with it.
PROFILES: dict[str, Tolerances] = {
    "exact": Tolerances(1e-9, 1e-9, 1e-6, 1e-12, 1e-9, 1e-9),
    "high": Tolerances(1e-9, 1e-9, 1e-9, 1e-10, 1e-7, 1e-7),
    "default": Tolerances(1e-6, 1e-6, 1e-6, 1e-9, 1e-6, 1e-6),
    "low": Tolerances(1e-4, 1e-4, 1e-4, 1e-6, 1e-4, 1e-4),
    "nlp": Tolerances(1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6),
}


def resolve_tolerances(tol: Tolerances | str) -> Tolerances:
    """``tol`` itself, or the :data:`PROFILES` entry it names; :class:`ConfigError` otherwise.

    What :func:`certify` does with its ``tol``; callers that take a profile
    name (``tmpc.solvers.solve(..., tolerances=)``) can resolve it up front.
    """
    if isinstance(tol, Tolerances):  # the common case: the loop and the solvers pass these
        return tol
    if isinstance(tol, str):
        profile = PROFILES.get(tol)
        if profile is not None:
            return profile
        raise ConfigError(
            f"unknown tolerance profile {tol!r}; use one of {', '.join(map(repr, PROFILES))} "
            "(tmpc.qp.certificate.PROFILES) or pass a tmpc.qp.certificate.Tolerances"
        )
    if all(hasattr(tol, name) for name in _TOLERANCE_FIELDS):  # e.g. from a reloaded module
        return tol
    raise ConfigError(
        f"tolerances must be a profile name ({', '.join(map(repr, PROFILES))}) or a "
        f"tmpc.qp.certificate.Tolerances, got {type(tol).__name__} {tol!r}"
    )


@dataclass(frozen=True)
class Certificate:
    """The KKT residuals of a candidate solution, and what they imply.

    Attributes
    ----------
    primal_residual:
        ``max(max(G x - h, 0), |A x - b|)``.
    dual_residual:
        ``|P x + q + Gᵀ y + Aᵀ y_eq|`` (stationarity).
    dual_sign:
        ``max(-y, 0)``: how negative the inequality duals are.
    complementarity:
        ``max_i |y_i| · |h_i - G_i x|``.
    duality_gap:
        ``|xᵀPx + qᵀx + hᵀy + bᵀy_eq|``.
    objective:
        ``½ xᵀPx + qᵀx``.
    slack:
        ``h - G x`` per row.
    y:
        The inequality duals that were checked.
    tolerances:
        The tolerances the verdict used.
    bounds:
        The scaled bound each residual was compared with.
    scales:
        The size of the data each residual is made of (what ``tolerances.relative``
        multiplies), so that :meth:`holds` can judge the same residuals at another
        profile without recomputing them.
    """

    primal_residual: float
    dual_residual: float
    dual_sign: float
    complementarity: float
    duality_gap: float
    objective: float
    slack: NDArray[np.float64] = field(repr=False)
    y: NDArray[np.float64] = field(repr=False)
    tolerances: Tolerances = field(repr=False)
    bounds: dict[str, float] = field(repr=False)
    scales: dict[str, float] = field(repr=False, default_factory=dict)

    def failures(self) -> list[str]:
        """One sentence per condition that does not hold (empty when optimal)."""
        values = self._values()
        return [
            f"{name} residual {values[name]:.3g} > {bound:.3g}"
            for name, bound in self.bounds.items()
            if not values[name] <= bound
        ]

    @property
    def optimal(self) -> bool:
        """True when every KKT condition holds within its tolerance."""
        return not self.failures()

    def holds(self, tolerances: Tolerances) -> bool:
        """True when the same residuals pass every bound of ``tolerances``."""
        bounds = _bounds(self.scales, tolerances)
        values = self._values()
        return all(values[name] <= bound for name, bound in bounds.items())

    @functools.cached_property
    def exact(self) -> bool:
        """True when the residuals hold at the ``exact`` profile (see :data:`PROFILES`).

        Computed once: the loop asks it of an answer on several paths.
        """
        return self.holds(PROFILES["exact"])

    def _values(self) -> dict[str, float]:
        return {
            "primal": self.primal_residual,
            "dual": self.dual_residual,
            "dual_sign": self.dual_sign,
            "complementarity": self.complementarity,
            "gap": self.duality_gap,
        }

    @property
    def active(self) -> NDArray[np.bool_]:
        """Rows whose slack is at most ``tolerances.active``."""
        return self.slack <= self.tolerances.active

    @property
    def strongly_active(self) -> NDArray[np.bool_]:
        """Active rows whose dual exceeds ``tolerances.strong``."""
        return self.active & (self.y > self.tolerances.strong)

    @property
    def weakly_active(self) -> NDArray[np.bool_]:
        """Active rows with a (near) zero dual: degenerate constraints."""
        return self.active & ~(self.y > self.tolerances.strong)


def certify(
    qp: QP,
    x: ArrayLike,
    y: ArrayLike | None = None,
    tol: Tolerances | str = "default",
    *,
    y_eq: ArrayLike | None = None,
) -> Certificate:
    """Check the KKT conditions of ``(x, y, y_eq)`` for ``qp``.

    Parameters
    ----------
    qp:
        The problem the candidate claims to solve.
    x:
        ``(n,)`` primal candidate.
    y:
        ``(m,)`` duals of the inequality rows (zeros when omitted: then only
        unconstrained optima can certify).
    tol:
        A :class:`Tolerances` or the name of one of :data:`PROFILES` (see
        :func:`resolve_tolerances`).
    y_eq:
        ``(p,)`` duals of the equality rows.
    """
    tolerances = resolve_tolerances(tol)
    x = _vector(x, qp.n, "x")
    y = np.zeros(qp.m) if y is None else _vector(y, qp.m, "y")
    duals_eq = _vector(y_eq, qp.p, "y_eq") if qp.A is not None and y_eq is not None else None
    kernels = compiled()
    if kernels is not None:
        try:
            values = kernels.kkt_residuals(qp.P, qp.q, qp.G, qp.h, x, y, qp.A, qp.b, duals_eq)
        except ValueError as error:  # NaN/inf in the candidate, or a size mismatch
            raise InvalidProblemError(str(error)) from None
    else:
        _check_finite(x, y, duals_eq)
        values = _residuals_numpy(qp, x, y, duals_eq)
    return certificate_from_residuals(values, y, tolerances)


def certificate_from_residuals(
    values: tuple[Any, ...], y: NDArray[np.float64], tolerances: Tolerances
) -> Certificate:
    """The :class:`Certificate` of the residual tuple of the ``kkt_residuals`` kernel.

    ``values`` is ``(slack, primal, stationarity, dual_sign, complementarity,
    |gap|, objective, |h|, |Gx|, |Px|, |q|, |Gᵀy|, |y|, |qᵀx|, eq_scale)``, as
    :func:`_residuals_numpy` and the compiled kernels return it; ``y`` the
    inequality duals they were computed with.
    """
    (slack, primal, dual, dual_sign, complementarity, gap, objective, h_inf, Gx_inf, Px_inf,
     q_inf, Gty_inf, y_inf, qx_abs, eq_scale) = values  # fmt: skip
    scale_obj = max(abs(objective), 1.0)
    scales = {
        "primal": max(h_inf, Gx_inf, eq_scale),
        "dual": max(Px_inf, q_inf, Gty_inf, eq_scale),
        "dual_sign": y_inf,
        "complementarity": scale_obj,
        "gap": max(scale_obj, qx_abs),
    }
    return Certificate(
        primal_residual=primal,
        dual_residual=dual,
        dual_sign=dual_sign,
        complementarity=complementarity,
        duality_gap=gap,
        objective=objective,
        slack=slack,
        y=y,
        tolerances=tolerances,
        bounds=_bounds(scales, tolerances),
        scales=scales,
    )


def _bounds(scales: dict[str, float], tolerances: Tolerances) -> dict[str, float]:
    """Each residual's bound: its absolute floor plus ``relative`` times its data's size."""
    floors = {
        "primal": tolerances.primal,
        "dual": tolerances.dual,
        "dual_sign": tolerances.dual,
        "complementarity": tolerances.gap,
        "gap": tolerances.gap,
    }
    return {name: floors[name] + tolerances.relative * scales[name] for name in floors}


def _residuals_numpy(
    qp: QP, x: NDArray[np.float64], y: NDArray[np.float64], y_eq: NDArray[np.float64] | None
) -> tuple[Any, ...]:
    """The residuals :func:`certify` compares, in NumPy (the reference of the C++ kernel).

    Returns ``(slack, primal, stationarity, dual_sign, complementarity, |gap|,
    objective, |h|, |Gx|, |Px|, |q|, |Gᵀy|, |y|, |qᵀx|, eq_scale)``.
    """
    Px = qp.P @ x
    Gx = qp.G @ x
    slack = qp.h - Gx
    Gty = qp.G.T @ y
    gradient = Px + qp.q + Gty
    primal = float(np.max(-slack, initial=0.0))
    qx = float(qp.q @ x)
    gap = float(x @ Px) + qx + float(qp.h @ y)
    eq_scale = 0.0
    if qp.A is not None:
        assert qp.b is not None
        y_eq = np.zeros(qp.p) if y_eq is None else y_eq
        primal = max(primal, float(np.max(np.abs(qp.A @ x - qp.b), initial=0.0)))
        Aty = qp.A.T @ y_eq
        gradient += Aty
        gap += float(qp.b @ y_eq)
        eq_scale = max(_norm(qp.b), _norm(Aty))
    objective = 0.5 * float(x @ Px) + qx
    return (
        slack, primal, _norm(gradient), float(np.max(-y, initial=0.0)),
        float(np.max(np.abs(y) * np.abs(slack), initial=0.0)), abs(gap), objective,
        _norm(qp.h), _norm(Gx), _norm(Px), _norm(qp.q), _norm(Gty), _norm(y), abs(qx), eq_scale,
    )  # fmt: skip


def _norm(v: NDArray[np.float64] | float) -> float:
    return float(np.max(np.abs(v), initial=0.0))


def _vector(value: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    array = real_array(value, name)  # not numeric, or complex: InvalidProblemError
    if array.shape != (size,):
        raise InvalidProblemError(f"{name} has shape {array.shape}, expected ({size},)")
    return array


def _check_finite(*arrays: NDArray[np.float64] | None) -> None:
    for name, array in zip(("x", "y", "y_eq"), arrays, strict=False):
        if array is not None and not np.isfinite(array).all():
            raise InvalidProblemError(f"{name} has NaN or infinite entries: it is not a solution")
