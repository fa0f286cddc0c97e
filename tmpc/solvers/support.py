"""Helpers shared by the solver adapters: silence, sparse data, failure diagnosis.

* :func:`silenced` — redirect the C-level ``stdout`` while a backend runs
  (OSQP prints "Polishing not needed" whatever its ``verbose``; HiGHS prints a
  banner when its first instance is built).
* :func:`csc` / :func:`upper_csc` / :func:`lower_csc` — SciPy CSC matrices in
  the layout each backend wants.
* :func:`signed_multipliers` — per-row duals ``y >= 0`` folded back into the
  signed multipliers of a :class:`~tmpc.qp.twosided.TwoSidedForm`, the
  inverse of :meth:`~tmpc.qp.twosided.TwoSidedForm.row_duals`, for dual
  warm starts.
* :func:`diagnose_failure` / :func:`diagnosed` — for backends that cannot
  tell an infeasible or unbounded QP from a numerical failure (CVXOPT's
  ``coneqp``, quadprog, ECOS and HiGHS on unbounded QPs, ProxQP): two small
  linear programs decide which it is.
* :func:`crossed_limits` / :func:`limits_form` — a constraint whose lower
  limit exceeds its upper one (an infeasible QP the two-sided backends cannot
  be given), found while converting the rows to the ``"form"`` setting.
* :func:`pop_form` — the tmpc-level setting ``"form"`` (``"two_sided"`` or
  ``"one_sided"``) that adapters of backends with native bounds accept.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from tmpc.errors import ConfigError, InfeasibleProblemError
from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_UNBOUNDED,
    Solution,
)
from tmpc.qp.twosided import TwoSidedForm, to_two_sided
from tmpc.solvers.limits import DEFAULT_TIME_LIMIT

__all__ = [
    "BACKENDS",
    "FORMS",
    "bounds_as_rows",
    "crossed_limits",
    "csc",
    "diagnose_failure",
    "diagnosed",
    "limits_form",
    "lower_csc",
    "one_sided_form",
    "pop_form",
    "signed_multipliers",
    "silenced",
    "upper_csc",
    "use_sparse",
]

#: Values of the tmpc-level ``"form"`` setting.
FORMS = ("two_sided", "one_sided")

_libc: Any = None


def _flush_c_stdout() -> None:
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(None)
        except OSError:  # pragma: no cover - no C runtime to talk to
            _libc = False
    if _libc:
        _libc.fflush(None)


@contextmanager
def silenced() -> Iterator[None]:
    """Send the process's file descriptor 1 to ``/dev/null`` inside the block.

    Python's ``sys.stdout`` is flushed before, and the C runtime's buffers
    before restoring, so that nothing a backend printed leaks out later.
    """
    sys.stdout.flush()
    _flush_c_stdout()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        _flush_c_stdout()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def csc(matrix: NDArray[np.float64]) -> sp.csc_matrix:
    """A dense matrix as CSC, explicit zeros dropped."""
    return sp.csc_matrix(matrix)


def upper_csc(matrix: NDArray[np.float64]) -> sp.csc_matrix:
    """The upper triangle of a symmetric matrix as CSC (OSQP, Clarabel)."""
    return sp.csc_matrix(np.triu(matrix))


def lower_csc(matrix: NDArray[np.float64]) -> sp.csc_matrix:
    """The lower triangle of a symmetric matrix as CSC (HiGHS's Hessian)."""
    return sp.csc_matrix(np.tril(matrix))


def signed_multipliers(form: TwoSidedForm, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed multiplier per constraint of ``form`` from duals ``y >= 0`` per row.

    The inverse of :meth:`TwoSidedForm.row_duals`: row ``i`` is
    ``side_i * scale_i`` times its constraint, so it contributes
    ``side_i * scale_i * y_i`` to that constraint's multiplier.
    """
    signed = np.zeros(form.n_bounds + form.n_general)
    np.add.at(signed, form.constraint, form.side * form.scale * np.asarray(y, dtype=float))
    return signed


def one_sided_form(qp: QP) -> TwoSidedForm:
    """``qp``'s rows as they are, in the :class:`TwoSidedForm` layout.

    No simple bounds, every row general with lower limit ``-inf``; used by
    the adapters' ``form="one_sided"`` setting.
    """
    m = qp.m
    return TwoSidedForm.from_parts(
        lb=np.zeros(0),
        ub=np.zeros(0),
        C=qp.G,
        l=np.full(m, -np.inf),
        u=qp.h.copy(),
        constraint=np.arange(m, dtype=np.int64),
        side=np.ones(m, dtype=np.int64),
        scale=np.ones(m),
    )


def bounds_as_rows(form: TwoSidedForm, n: int) -> TwoSidedForm:
    """``form`` with its simple bounds turned into general rows ``e_jᵀ x``.

    Only columns with a finite bound get a row; they come first, in column
    order, before the general rows of ``form``.
    """
    if not form.n_bounds:
        return form
    columns = np.flatnonzero(np.isfinite(form.lb) | np.isfinite(form.ub))
    position = np.full(n, -1, dtype=np.int64)
    position[columns] = np.arange(columns.size)
    is_bound = form.constraint < form.n_bounds
    constraint = np.where(
        is_bound, position[np.minimum(form.constraint, n - 1)], form.constraint - n + columns.size
    )
    return TwoSidedForm.from_parts(
        lb=np.zeros(0),
        ub=np.zeros(0),
        C=np.vstack([np.eye(n)[columns], form.C]),
        l=np.concatenate([form.lb[columns], form.l]),
        u=np.concatenate([form.ub[columns], form.u]),
        constraint=constraint.astype(np.int64),
        side=form.side,
        scale=form.scale,
    )


def pop_form(settings: dict[str, Any], default: str) -> tuple[str, dict[str, Any]]:
    """Split the tmpc-level ``"form"`` setting from the backend's settings."""
    rest = dict(settings)
    form = rest.pop("form", default)
    if form not in FORMS:
        raise ConfigError(
            f"setting form={form!r} is not one of {', '.join(FORMS)}: "
            "'two_sided' passes bounds and two-sided rows natively, 'one_sided' passes G z <= h"
        )
    return form, rest


#: Values of the tmpc-level ``"backend"`` setting (PIQP, ProxQP).
BACKENDS = ("auto", "dense", "sparse")
#: ``"auto"`` picks the sparse backend from this many variables on ...
SPARSE_MIN_VARIABLES = 100
#: ... when at most this fraction of ``[P; G; A]`` is non-zero.
SPARSE_MAX_DENSITY = 0.1


def use_sparse(qp: QP, backend: str) -> bool:
    """Whether a backend with dense and sparse variants should take the sparse one.

    ``"auto"``: sparse for ``n >= 100`` variables with ``[P; G; A]`` at most 10 %
    non-zero. Measured with PIQP 0.7 / ProxQP 0.8 on one thread: on QUADCMPC3
    (n = 384, 0.8 % non-zero) sparse takes 3.4 / 3.6 ms against 47 / 43 ms
    dense; on the condensed WHLIPBAL0 (n = 50, dense P) 0.50 / 0.68 ms against
    0.21 / 0.30 ms.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"setting backend={backend!r} is not one of {', '.join(BACKENDS)}")
    if backend != "auto":
        return backend == "sparse"
    if qp.n < SPARSE_MIN_VARIABLES:
        return False
    nonzero = np.count_nonzero(qp.P) + np.count_nonzero(qp.G)
    rows = qp.n + qp.m
    if qp.A is not None:
        nonzero += np.count_nonzero(qp.A)
        rows += qp.p
    return bool(nonzero <= SPARSE_MAX_DENSITY * rows * qp.n)


def crossed_limits(form: TwoSidedForm) -> str | None:
    """A message when some constraint of ``form`` has its lower limit above its upper one.

    Two one-sided rows ``g z <= u`` and ``-g z <= -l`` with ``l > u`` are an
    infeasibility certificate on their own; backends given such bounds crash
    (OSQP's data check) or return nonsense (ProxQP), so the adapters answer
    ``"infeasible"`` without calling them.
    """
    lower = np.concatenate([form.lb, form.l])
    upper = np.concatenate([form.ub, form.u])
    gap = lower - upper
    scale = 1e-12 * np.maximum(np.maximum(np.abs(lower), np.abs(upper)), 1.0)
    crossed = np.flatnonzero(np.nan_to_num(gap, nan=-np.inf) > scale)
    if not crossed.size:
        return None
    j = int(crossed[0])
    rows = np.flatnonzero(form.constraint == j)
    return (
        f"{crossed.size} constraint(s) with lower limit above upper limit "
        f"(first: {lower[j]:.6g} > {upper[j]:.6g}, rows {rows.tolist()})"
    )


def limits_form(qp: QP, layout: str) -> TwoSidedForm:
    """``qp``'s rows in ``layout``: the ``"form"`` setting of :func:`pop_form`.

    ``"two_sided"`` merges the rows (:func:`~tmpc.qp.twosided.to_two_sided`),
    ``"one_sided"`` keeps them (:func:`one_sided_form`).

    Raises
    ------
    InfeasibleProblemError
        With the message of :func:`crossed_limits` when some limits cross: an
        infeasibility certificate, which :meth:`SolverAdapter.solve
        <tmpc.solvers.base.SolverAdapter.solve>` answers as ``"infeasible"``
        without calling the backend.
    """
    form = to_two_sided(qp) if layout == "two_sided" else one_sided_form(qp)
    crossed = crossed_limits(form)
    if crossed is not None:
        raise InfeasibleProblemError(crossed)
    return form


def diagnosed(solution: Solution, qp: QP) -> Solution:
    """``solution`` with a ``"failed"``/``"max_iter"`` status replaced by the diagnosis.

    Calls :func:`diagnose_failure`; its time is added to ``solve_time`` and
    the finding to ``raw_status``. Other statuses pass through unchanged.
    """
    if solution.status not in (STATUS_FAILED, STATUS_MAX_ITER):
        return solution
    start = time.perf_counter()
    diagnosis = diagnose_failure(qp)
    solution.solve_time += time.perf_counter() - start
    if diagnosis is not None:
        solution.raw_status = f"{solution.raw_status}; diagnosed {diagnosis} by a linear program"
        solution.status = diagnosis
        solution.x = solution.y = solution.y_eq = None
    return solution


#: Options of the diagnosis LPs (SciPy's HiGHS): bounded in time like a backend call.
LP_OPTIONS = {"time_limit": DEFAULT_TIME_LIMIT}


def diagnose_failure(qp: QP) -> str | None:
    """``"infeasible"``, ``"unbounded"`` or ``None`` for a QP a backend failed on.

    Two linear programs, solved with SciPy's HiGHS:

    1. feasibility: ``find z`` with ``G z <= h``, ``A z = b`` — no such point
       means the QP is infeasible;
    2. a descent ray: ``min qᵀd`` over ``P d = 0``, ``A d = 0``, ``G d <= 0``,
       ``-1 <= d <= 1`` — a negative optimum (beyond round-off) is a direction
       along which the objective decreases without bound.

    ``None`` means neither: the failure was numerical (or an LP ran past
    :data:`~tmpc.solvers.limits.DEFAULT_TIME_LIMIT`).
    """
    from scipy.optimize import linprog

    n = qp.n
    A_eq = qp.A if qp.A is not None else None
    feasibility = linprog(
        np.zeros(n),
        A_ub=qp.G if qp.m else None,
        b_ub=qp.h if qp.m else None,
        A_eq=A_eq,
        b_eq=qp.b if A_eq is not None else None,
        bounds=(None, None),
        method="highs",
        options=LP_OPTIONS,
    )
    if feasibility.status == 2:
        return STATUS_INFEASIBLE
    if feasibility.status != 0:
        return None
    ray_eq = qp.P if qp.A is None else np.vstack([qp.P, qp.A])
    ray = linprog(
        qp.q,
        A_ub=qp.G if qp.m else None,
        b_ub=np.zeros(qp.m) if qp.m else None,
        A_eq=ray_eq,
        b_eq=np.zeros(ray_eq.shape[0]),
        bounds=(-1.0, 1.0),
        method="highs",
        options=LP_OPTIONS,
    )
    scale = max(float(np.abs(qp.q).max(initial=0.0)), 1.0)
    if ray.status == 0 and ray.fun < -1e-9 * scale:
        return STATUS_UNBOUNDED
    return None
