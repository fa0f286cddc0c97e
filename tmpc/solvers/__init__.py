"""One call to the paper's seven QP solvers, with certified answers.

>>> from tmpc.solvers import solve
>>> solution = solve(qp, "daqp")            # doctest: +SKIP
>>> solution.x, solution.y, solution.certificate.optimal  # doctest: +SKIP

``solve`` validates the warm start, calls the adapter, then checks the KKT
conditions of the answer with :func:`tmpc.qp.certificate.certify` at the solver's
tolerance (:attr:`SolverAdapter.certify_tolerances`). A status flag alone is never
trusted. **An answer returned as optimal is exact**: one whose residuals do not
hold at the ``exact`` profile (an interior-point or ADMM answer, or an active-set
answer that stopped short) is replaced by the vertex of its active set
(:func:`tmpc.qp.polish.exact_vertex`), or else re-solved by DAQP, an exact
active-set method; when neither certifies it is returned ``"uncertified"``, with
the reason in ``raw_status``, never as optimal.

What each backend can do (warm starts, exactness, persistent workspace, known
conformance exceptions) is stated as class attributes of its adapter,
documented on :class:`SolverAdapter`.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

from tmpc.errors import (
    InfeasibleProblemError,
    SolverFailedError,
    TmpcError,
    UnboundedProblemError,
)
from tmpc.qp.certificate import PROFILES, Tolerances, certify, resolve_tolerances
from tmpc.qp.polish import exact_vertex, vertex_candidates
from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_OPTIMAL,
    STATUS_UNBOUNDED,
    STATUS_UNCERTIFIED,
    Solution,
    WarmStart,
)
from tmpc.solvers.base import SolverAdapter, registered, solver_name
from tmpc.solvers.base import get_adapter as _get_registered_adapter

__all__ = [
    "CERTIFY_TOLERANCES",
    "CONFORMANCE_EXCEPTIONS",
    "EXTRA_SOLVERS",
    "SOLVERS",
    "Solution",
    "SolverAdapter",
    "WarmStart",
    "available_solvers",
    "get_adapter",
    "solve",
    "solver_name",
]

#: The seven solvers of the paper, in its order.
SOLVERS: tuple[str, ...] = ("cvxopt", "daqp", "ecos", "highs", "piqp", "proxqp", "qpoases")
#: Further backends, installed by the ``extras`` extra.
EXTRA_SOLVERS: tuple[str, ...] = ("osqp", "clarabel", "quadprog")
#: The exact active-set method (a dependency of tmpc) that re-solves an answer no
#: vertex of whose active set certifies.
EXACT_FALLBACK = "daqp"

# Derived from the adapter classes on first use (module ``__getattr__`` below),
# so that importing tmpc.solvers does not import every adapter module.
#: Each solver's :attr:`SolverAdapter.certify_tolerances`, by name.
CERTIFY_TOLERANCES: dict[str, Tolerances]
#: Every adapter's :attr:`SolverAdapter.conformance_exceptions` as
#: ``(solver, problem) -> reason``: the pairs that do not certify at the solver's tolerance.
CONFORMANCE_EXCEPTIONS: dict[tuple[str, str], str]


_ADAPTER_MODULES = tuple(f"tmpc.solvers.{name}_" for name in SOLVERS + EXTRA_SOLVERS)
_loaded = False


def _load_adapters() -> None:
    # Importing an adapter module registers it; the backends themselves are
    # imported lazily inside each adapter, so a missing backend costs nothing.
    # An adapter file that does not exist (yet) is simply not registered; any
    # other import error inside an adapter propagates.
    global _loaded
    if not _loaded:
        for module in _ADAPTER_MODULES:
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as error:
                if error.name != module:
                    raise
        _loaded = True


def __getattr__(name: str) -> Any:
    # CERTIFY_TOLERANCES and CONFORMANCE_EXCEPTIONS, computed from the registry (PEP 562)
    if name == "CERTIFY_TOLERANCES":
        _load_adapters()
        return {solver: cls.certify_tolerances for solver, cls in registered().items()}
    if name == "CONFORMANCE_EXCEPTIONS":
        _load_adapters()
        return {
            (solver, problem): reason
            for solver, cls in registered().items()
            for problem, reason in cls.conformance_exceptions.items()
        }
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get_adapter(name: str) -> SolverAdapter:
    """The adapter for ``name``, in any case (registering every adapter first), or a clear error."""
    _load_adapters()
    return _get_registered_adapter(name)


def available_solvers() -> list[str]:
    """Names of the registered solvers whose backend is installed."""
    _load_adapters()
    return [name for name, cls in registered().items() if cls.available()]


def solve(
    qp: QP,
    solver: str,
    warm_start: WarmStart | None = None,
    settings: dict[str, Any] | None = None,
    *,
    tolerances: Tolerances | str | None = None,
    check: bool = True,
) -> Solution:
    """Solve ``qp`` with ``solver`` and certify the answer.

    Parameters
    ----------
    qp:
        The problem.
    solver:
        One of :data:`SOLVERS` (or :data:`EXTRA_SOLVERS`), in any case
        (:func:`solver_name`); ``Solution.solver`` holds the canonical name.
    warm_start:
        Primal/dual guess and/or initial working set; each backend uses what it
        can, and ``Solution.warm_start_used`` says whether it did.
    settings:
        Backend settings overriding the adapter's defaults
        (:attr:`SolverAdapter.default_settings`), among them ``time_limit``:
        seconds one backend call may run (10 by default, see
        :mod:`tmpc.solvers.limits`). An unknown key raises
        :class:`~tmpc.errors.ConfigError` naming it and the keys the solver accepts.
    tolerances:
        Certification tolerances; the adapter's
        :attr:`~SolverAdapter.certify_tolerances` when omitted.
    check:
        When true (default), raise :class:`~tmpc.errors.InfeasibleProblemError`,
        :class:`~tmpc.errors.UnboundedProblemError` or
        :class:`~tmpc.errors.SolverFailedError` instead of returning a
        solution that is not certified optimal. When false, the returned
        solution's ``status`` and ``certificate`` say what happened. An
        exception raised by the backend itself (a crash) becomes
        :class:`~tmpc.errors.SolverFailedError`, or with ``check=False`` a
        ``"failed"`` solution whose ``raw_status`` holds the exception.
    """
    _load_adapters()
    adapter = get_adapter(solver)
    solver = adapter.name  # the canonical spelling, for the messages and the Solution
    tolerances = None if tolerances is None else resolve_tolerances(tolerances)
    try:
        if warm_start is not None:
            warm_start.check(qp)  # shapes and finiteness, before any backend sees it
        solution = adapter.solve(qp, warm_start, settings or {})
    except TmpcError:  # a bad warm start or setting, a missing backend
        raise
    except Exception as error:  # a backend crash: anything its binding raises
        if check:
            raise SolverFailedError(
                f"{solver} crashed on a QP with n={qp.n}, m={qp.m}, p={qp.p}: "
                f"{type(error).__name__}: {error}; try another solver, and report the "
                "problem (qp.P, q, G, h, A, b) to the backend's maintainers"
            ) from error
        solution = Solution(
            None, None, None, STATUS_FAILED, solver, raw_status=f"{type(error).__name__}: {error}"
        )
    if solution.status == STATUS_OPTIMAL and solution.x is not None:
        tolerances = adapter.certify_tolerances if tolerances is None else tolerances
        _certify(solution, qp, tolerances)
        _make_exact(solution, qp, tolerances, adapter.exact_vertex)
    if check:
        raise_for_status(solution, qp)
    return solution


def _certify(solution: Solution, qp: QP, tolerances: Tolerances | str) -> None:
    """Attach the certificate of an optimal ``solution``; ``"uncertified"`` when it fails."""
    assert solution.x is not None
    try:
        solution.certificate = certify(qp, solution.x, solution.y, tolerances, y_eq=solution.y_eq)
    except ValueError as error:  # NaN in the answer, wrong dual shape
        solution.status = STATUS_UNCERTIFIED
        solution.raw_status = f"{solution.raw_status}; {error}"
    else:
        if not solution.certificate.optimal:
            solution.status = STATUS_UNCERTIFIED


def _make_exact(solution: Solution, qp: QP, tolerances: Tolerances, vertex: bool) -> None:
    """Replace a certified answer that is not exact by the exact optimum, or mark it uncertified.

    Only the answer of an exact active-set method (``vertex``, the adapter's
    ``exact_vertex``) that holds at the ``exact`` profile is kept as it is: small
    residuals alone do not make an interior-point answer exact on an
    ill-conditioned P (a stationarity residual r leaves |z - z*| up to r / λ_min(P)).
    An answer that failed certification but holds at the ``low`` profile is
    ε-optimal too, and gets the same treatment; one that fails
    even ``low`` stays ``"uncertified"``: the backend failed, and the caller
    chooses the fallback.
    """
    assert solution.x is not None
    certificate = solution.certificate
    if certificate is None:  # the answer held NaN: nothing to start from
        return
    certified = solution.status == STATUS_OPTIMAL
    if not certified and not certificate.holds(PROFILES["low"]):
        return
    if certified and vertex and certificate.exact:
        return
    start = time.perf_counter()
    found = exact_vertex(qp, solution.x, solution.y)
    how = "the exact vertex of its active set"
    if found is None and solution.solver != EXACT_FALLBACK:
        found = _exact_resolve(qp, solution)
        how = f"re-solved exactly by {EXACT_FALLBACK}"
    solution.exact_time = time.perf_counter() - start
    if found is None:
        solution.status = STATUS_UNCERTIFIED
        solution.raw_status = (
            f"{solution.raw_status}; not exact: no vertex of its active set holds at the "
            f"exact profile and {EXACT_FALLBACK} did not certify either"
        )
        return
    solution.x, solution.y, solution.y_eq, _ = found
    solution.certificate = certify(qp, solution.x, solution.y, tolerances, y_eq=solution.y_eq)
    solution.status = STATUS_OPTIMAL if solution.certificate.optimal else STATUS_UNCERTIFIED
    solution.raw_status = f"{solution.raw_status}; {how}"


def _exact_resolve(qp: QP, solution: Solution) -> tuple[Any, Any, Any, Any] | None:
    """DAQP's answer, started from the answer's tight rows, when it is exact; else ``None``."""
    assert solution.x is not None
    working = vertex_candidates(qp, solution.x, solution.y)[0]
    try:
        exact = solve(qp, EXACT_FALLBACK, WarmStart(active=working), check=False)
    except TmpcError:  # DAQP itself unavailable or refusing the problem
        return None
    if exact.status != STATUS_OPTIMAL or exact.certificate is None or not exact.certificate.exact:
        return None
    return exact.x, exact.y, exact.y_eq, exact.certificate


def raise_for_status(solution: Solution, qp: QP) -> None:
    """Raise the matching tmpc error unless ``solution`` is certified optimal."""
    if solution.optimal:
        return
    where = f"{solution.solver} on a QP with n={qp.n}, m={qp.m}, p={qp.p}"
    if solution.status == STATUS_INFEASIBLE:
        raise InfeasibleProblemError(
            f"{where}: the problem is infeasible ({solution.raw_status}); check the constraint "
            "limits and the parameter θ (e.g. an initial state outside the state box)"
        )
    if solution.status == STATUS_UNBOUNDED:
        raise UnboundedProblemError(
            f"{where}: the objective is unbounded below ({solution.raw_status}); P is singular "
            "along a direction the constraints do not limit: add a cost or a bound"
        )
    if solution.status == STATUS_UNCERTIFIED and solution.certificate is not None:
        reasons = "; ".join(solution.certificate.failures())
        raise SolverFailedError(
            f"{where}: the answer failed certification ({reasons}); try a tighter solver "
            "setting, another solver, or a looser tolerance profile"
        )
    raise SolverFailedError(
        f"{where}: no optimal answer (status {solution.status!r}, backend said "
        f"{solution.raw_status!r}); try another solver, or raise its iteration limit or "
        "its time_limit setting"
    )
