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

Limits (checked with daqp 0.11.0): ``iter_limit`` (exit flag -4) and DAQP's own
wall-time limit ``time_limit`` (seconds, exit flag -7), which the common
``time_limit`` setting becomes; both end ``"max_iter"``. DAQP reports infeasible
(-1) and unbounded (-3) QPs itself, but not *inconsistent equality rows*
(``x0 = 0`` and ``x0 = 1``): a cold solve then stops with -6, as for a rejected
working set. So a failed answer is diagnosed by the linear programs of
:func:`tmpc.solvers.support.diagnosed` (``detects_infeasibility`` is false).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.qp.program import QP
from tmpc.qp.solution import STATUS_FAILED, STATUS_OPTIMAL, Solution, WarmStart
from tmpc.qp.twosided import TwoSidedForm, to_two_sided
from tmpc.solvers.base import RawAnswer, Settings, SolverAdapter, Timer, register, status_map

DAQP_INF = 1e30
SENSE_ACTIVE = 1
SENSE_LOWER = 2
SENSE_EQUALITY = 5
EXITFLAG_OVERDETERMINED = -6
_STATUS = status_map(optimal=(1, 2), infeasible=(-1,), unbounded=(-3,), max_iter=(-4, -7))
#: What DAQP's exit flags other than optimal mean (``raw_status`` of such an answer).
_EXIT_REASONS = {
    -1: "infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit (iter_limit) reached",
    -5: "nonconvex problem",
    -6: "overdetermined working set (dependent active or equality rows)",
    -7: "time limit (time_limit) reached",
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


@dataclass(slots=True)
class DaqpData:
    """``qp`` in DAQP's form, with the two-sided form that maps the duals back.

    Attributes
    ----------
    form:
        The two-sided form of ``qp``'s inequality rows.
    rows:
        ``(A, bupper, blower)`` of ``daqp.solve``: simple bounds, general rows,
        then the equality rows (``blower = bupper = b``).
    cold_sense:
        The ``sense`` flags of a cold start (equalities marked).
    guess:
        ``cold_sense`` with ``WarmStart.active`` marked as the initial working
        set, or ``None`` without one.
    """

    form: TwoSidedForm
    rows: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    cold_sense: NDArray[np.int32]
    guess: NDArray[np.int32] | None

    @classmethod
    def of(cls, qp: QP, warm_start: WarmStart | None) -> DaqpData:
        """Convert ``qp``, marking ``warm_start.active`` (if any) as the working set."""
        form = to_two_sided(qp)
        A, bupper, blower, cold_sense = daqp_arrays(qp, form)
        guess = None
        if warm_start is not None and warm_start.active is not None:
            guess = working_set_sense(form, cold_sense, warm_start.active)
        return cls(form, (A, bupper, blower), cold_sense, guess)

    @property
    def sense(self) -> NDArray[np.int32]:
        """The flags to start from: the guess if any, otherwise a cold start."""
        return self.cold_sense if self.guess is None else self.guess

    def answer(self, qp: QP, x: Any, exitflag: Any, info: dict[str, Any], warm: bool) -> RawAnswer:
        """DAQP's ``(x, exitflag, info)`` in tmpc's conventions."""
        flag = int(exitflag)
        status = _STATUS.get(flag, STATUS_FAILED)
        reason = flag if status == STATUS_OPTIMAL else f"{flag}: {_EXIT_REASONS.get(flag, '?')}"
        raw = RawAnswer(status, reason, int(info.get("iterations", -1)), warm)
        if status == STATUS_OPTIMAL:
            # lam: DAQP's signed multiplier per constraint (> 0 upper side active, < 0 lower),
            # bounds and general rows first, then the equalities (tmpc's y_eq, same sign)
            lam = np.asarray(info.get("lam", np.zeros(self.cold_sense.size)), dtype=float)
            raw.x = np.asarray(x, dtype=float)
            raw.y = self.form.row_duals(lam)
            raw.y_eq = lam[lam.size - qp.p :].copy() if qp.p else None
        return raw


@register
class DaqpAdapter(
    SolverAdapter,
    name="daqp",
    consumes=("active",),
    exact_vertex=True,
    exact_hot=True,
    persistent_workspace=True,
    time_limit_option="time_limit",
    # iter_limit: DAQP's Python default, spelled out (a bound of every call)
    default_settings={"primal_tol": 1e-9, "dual_tol": 1e-12, "iter_limit": 10_000},
):
    """DAQP through its own Python API (``daqp.solve``)."""

    @classmethod
    def backend_options(cls) -> list[str]:
        """The keys of ``daqp.Model().settings``."""
        import daqp

        return list(daqp.Model().settings)

    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """``daqp.solve``; a working-set guess DAQP rejects (exit flag -6) is retried cold."""
        import daqp

        with timer.setup:
            data = DaqpData.of(qp, warm)
        used = data.guess is not None
        with timer.solve:
            x, _, exitflag, info = daqp.solve(qp.P, qp.q, *data.rows, data.sense, **settings)
            rejected = used and exitflag == EXITFLAG_OVERDETERMINED and not timer.expired()
            if rejected:  # a rejected guess: solve cold
                used = False
                x, _, exitflag, info = daqp.solve(
                    qp.P, qp.q, *data.rows, data.cold_sense, **settings
                )
        return data.answer(qp, x, exitflag, info, used)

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
        Overrides of :attr:`DaqpAdapter.default_settings`, checked here (an
        unknown key raises :class:`~tmpc.errors.ConfigError`; ``time_limit``
        becomes DAQP's own).
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.settings, self.time_limit = DaqpAdapter.backend_settings(settings or {})
        self._model: Any = None
        self._matrices: tuple[Any, ...] | None = None

    def _same(self, qp: QP) -> bool:
        """True when ``qp`` shares the workspace's matrices (by identity) and row count."""
        if self._matrices is None:
            return False
        P, G, A, m = self._matrices
        return qp.P is P and qp.G is G and qp.A is A and qp.m == m

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Solution:
        """Update and solve when the matrices match the previous QP's, otherwise set up."""
        timer = Timer(self.time_limit)
        with timer.setup:
            data = DaqpData.of(qp, warm_start)
            ok = self._update(qp, data) if self._same(qp) else self._setup(qp, data)
        with timer.solve:
            x, _, exitflag, info = self._model.solve() if ok else (None, 0, 0, {})
        raw = data.answer(qp, x, exitflag, info, data.guess is not None)
        if raw.status != STATUS_OPTIMAL:
            self._matrices = None
        return DaqpAdapter.to_solution(qp, raw, timer)

    def _update(self, qp: QP, data: DaqpData) -> bool:
        """New ``q``, limits (and ``sense`` with a guess) in the workspace; True when accepted."""
        _, bupper, blower = data.rows
        flag = self._model.update(f=qp.q, bupper=bupper, blower=blower, sense=data.guess)
        return bool(flag >= 0)

    def _setup(self, qp: QP, data: DaqpData) -> bool:
        """A fresh workspace for ``qp``'s matrices; True when DAQP accepted them."""
        import daqp

        self._model = daqp.Model()
        ok = self._model.setup(qp.P, qp.q, *data.rows, data.sense)[0] >= 0
        self._model.settings = {**self._model.settings, **self.settings}
        self._matrices = (qp.P, qp.G, qp.A, qp.m)
        return bool(ok)
