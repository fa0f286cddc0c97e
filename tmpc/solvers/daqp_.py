"""DAQP (dual active-set), called directly so that a working set reaches it.

DAQP solves ``min ½xᵀHx + fᵀx`` s.t. ``blower <= A x <= bupper``, where the
first ``ms`` entries of the bounds are simple bounds on ``x[:ms]``. tmpc's
one-sided rows are merged back into that form by
:func:`tmpc.qp.twosided.to_two_sided` (simple bounds, two-sided general
rows); equality rows are general constraints with ``sense = 5``.

A :class:`~tmpc.solvers.WarmStart` working set becomes ``sense`` flags
(``1`` active upper, ``3`` active lower). DAQP rejects an overdetermined
working set (exit flag -6); the adapter then solves cold and reports
``warm_start_used = False``. Duals come back as DAQP's signed ``lam`` (``> 0``
upper active, ``< 0`` lower active) and are mapped to one ``y >= 0`` per row.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_OPTIMAL,
    STATUS_UNBOUNDED,
    Solution,
    WarmStart,
)
from tmpc.qp.twosided import TwoSidedForm, to_two_sided
from tmpc.solvers.base import SolverAdapter, register

DAQP_INF = 1e30
SENSE_ACTIVE = 1
SENSE_LOWER = 2
SENSE_EQUALITY = 5
EXITFLAG_OVERDETERMINED = -6
_STATUS = {
    1: STATUS_OPTIMAL,
    2: STATUS_OPTIMAL,
    -1: STATUS_INFEASIBLE,
    -3: STATUS_UNBOUNDED,
    -4: STATUS_MAX_ITER,
}


def daqp_arrays(
    qp: QP, form: TwoSidedForm
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int32]]:
    """``(A, bupper, blower, sense)`` for ``daqp.solve``: bounds, general rows, equalities."""
    bupper = np.minimum(form.upper, DAQP_INF)
    blower = np.maximum(form.lower, -DAQP_INF)
    A = form.C
    if qp.p:
        assert qp.A is not None and qp.b is not None
        A = np.vstack([A, qp.A])
        bupper = np.concatenate([bupper, qp.b])
        blower = np.concatenate([blower, qp.b])
    sense = np.zeros(bupper.size, dtype=np.int32)
    if qp.p:
        sense[bupper.size - qp.p :] = SENSE_EQUALITY
    return A, bupper, blower, sense


#: DAQP sense flag per guessed status (-1 lower active, 0 inactive, +1 upper active).
_SENSE_OF_STATUS = np.array([SENSE_ACTIVE | SENSE_LOWER, 0, SENSE_ACTIVE], dtype=np.int32)


def working_set_sense(
    form: TwoSidedForm, sense: NDArray[np.int32], active: NDArray[np.bool_]
) -> NDArray[np.int32]:
    """DAQP ``sense`` flags marking the rows of ``active`` as the initial working set."""
    guess = form.working_set(active)
    if guess.size == sense.size:
        return _SENSE_OF_STATUS[guess + 1]
    flagged = sense.copy()
    flagged[: guess.size] = _SENSE_OF_STATUS[guess + 1]
    return flagged


@register
class DaqpAdapter(SolverAdapter):
    """DAQP through its own Python API (``daqp.solve``)."""

    name = "daqp"
    module = "daqp"
    install_hint = "pip install daqp"
    uses_working_set = True
    default_settings: ClassVar[dict[str, Any]] = {"primal_tol": 1e-9, "dual_tol": 1e-12}

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        import daqp

        start = time.perf_counter()
        form = to_two_sided(qp)
        A, bupper, blower, cold_sense = daqp_arrays(qp, form)
        sense = cold_sense
        use_working_set = warm_start is not None and warm_start.active is not None
        if use_working_set:
            assert warm_start is not None and warm_start.active is not None
            sense = working_set_sense(form, cold_sense, warm_start.active)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        x, _, exitflag, info = daqp.solve(qp.P, qp.q, A, bupper, blower, sense, **settings)
        if use_working_set and exitflag == EXITFLAG_OVERDETERMINED:
            use_working_set = False
            x, _, exitflag, info = daqp.solve(qp.P, qp.q, A, bupper, blower, cold_sense, **settings)
        solve_time = time.perf_counter() - start
        status = _STATUS.get(int(exitflag), STATUS_FAILED)
        lam = np.asarray(info.get("lam", np.zeros(bupper.size)), dtype=float)
        optimal = status == STATUS_OPTIMAL
        n_eq = qp.p
        return Solution(
            x=np.asarray(x, dtype=float) if optimal else None,
            y=form.row_duals(lam) if optimal else None,
            y_eq=lam[lam.size - n_eq :].copy() if optimal and n_eq else None,
            status=status,
            solver=self.name,
            iterations=int(info.get("iterations", -1)),
            setup_time=setup_time,
            solve_time=solve_time,
            warm_start_used=use_working_set,
            raw_status=int(exitflag),
        )

    @staticmethod
    def sequence(settings: dict[str, Any] | None = None) -> DaqpSequence:
        """A persistent DAQP workspace for QPs that share ``P``, ``G`` and ``A``."""
        return DaqpSequence(settings)


class DaqpSequence:
    """DAQP over QPs sharing ``P``, ``G`` and ``A``: one workspace, ``P`` factored once.

    This is how DAQP is meant to run inside an MPC loop (``daqp.Model``: set
    up once, then ``update`` the vectors and solve). The first :meth:`solve`,
    and any solve whose matrices or row structure differ from the previous
    QP's (compared by identity: the QPs of one :class:`~tmpc.qp.parametric.ParametricQP`
    share them), runs ``setup``; every other solve only updates ``q``, the
    limits and, with a working-set guess, ``sense`` — otherwise DAQP starts
    from the previous working set. Answers are raw, like
    :meth:`DaqpAdapter.solve`. Not thread-safe: one sequence per thread.

    Parameters
    ----------
    settings:
        DAQP settings (the adapter's defaults when omitted).
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.settings = {**DaqpAdapter.default_settings, **(settings or {})}
        self._model: Any = None
        self._matrices: tuple[Any, ...] | None = None

    def _same(self, qp: QP) -> bool:
        if self._matrices is None:
            return False
        P, G, A, m = self._matrices
        return qp.P is P and qp.G is G and qp.A is A and qp.m == m

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Solution:
        """Update and solve when the matrices match the previous QP's, otherwise set up."""
        import daqp

        start = time.perf_counter()
        form = to_two_sided(qp)
        A, bupper, blower, sense = daqp_arrays(qp, form)
        use_working_set = warm_start is not None and warm_start.active is not None
        if use_working_set:
            assert warm_start is not None and warm_start.active is not None
            sense = working_set_sense(form, sense, warm_start.active)
        if self._same(qp):
            ok = (
                self._model.update(
                    f=qp.q, bupper=bupper, blower=blower, sense=sense if use_working_set else None
                )
                >= 0
            )
        else:
            self._model = daqp.Model()
            ok = self._model.setup(qp.P, qp.q, A, bupper, blower, sense)[0] >= 0
            self._model.settings = {**self._model.settings, **self.settings}
            self._matrices = (qp.P, qp.G, qp.A, qp.m)
        setup_time = time.perf_counter() - start
        start = time.perf_counter()
        x, _, exitflag, info = self._model.solve() if ok else (None, 0, 0, {})
        solve_time = time.perf_counter() - start
        status = _STATUS.get(int(exitflag), STATUS_FAILED)
        if status != STATUS_OPTIMAL:
            self._matrices = None
        optimal = status == STATUS_OPTIMAL
        lam = np.asarray(info.get("lam", np.zeros(bupper.size)), dtype=float)
        return Solution(
            x=np.asarray(x, dtype=float) if optimal else None,
            y=form.row_duals(lam) if optimal else None,
            y_eq=lam[lam.size - qp.p :].copy() if optimal and qp.p else None,
            status=status,
            solver="daqp",
            iterations=int(info.get("iterations", -1)),
            setup_time=setup_time,
            solve_time=solve_time,
            warm_start_used=use_working_set,
            raw_status=int(exitflag),
        )
