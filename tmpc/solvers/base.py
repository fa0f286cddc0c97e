"""What every solver adapter shares: the capability facts, the template ``solve``, the registry.

An adapter is one file per backend (``tmpc/solvers/<name>_.py``) holding a
subclass of :class:`SolverAdapter` registered with :func:`register`. The
subclass states what the backend can do as class keywords that become class
attributes (``class OsqpAdapter(SolverAdapter, name="osqp", consumes=("x", "y"))``)
and writes one hook, :meth:`SolverAdapter._call`: turn a :class:`~tmpc.qp.program.QP`
into the backend's data, call it, and return a :class:`RawAnswer` with the duals in
tmpc's convention (``y >= 0`` for the rows ``G z <= h`` in row order).

:meth:`SolverAdapter.solve` does the rest, the same for every backend: it
merges the settings into the defaults and checks them (an unknown key raises
:class:`~tmpc.errors.ConfigError`; the common ``time_limit`` becomes the backend's
own limit, :mod:`tmpc.solvers.limits`), owns the two clocks (:class:`Timer`),
diagnoses failures of backends that cannot tell an infeasible QP from a numerical
failure, and builds the :class:`Solution`. :func:`tmpc.solvers.solve` then certifies it.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError, InfeasibleProblemError, SolverNotAvailableError
from tmpc.qp.certificate import PROFILES, Tolerances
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
from tmpc.solvers.limits import DEFAULT_TIME_LIMIT, TIME_LIMIT, Timer, backend_settings, stopwatch
from tmpc.solvers.support import diagnosed

__all__ = [
    "RawAnswer",
    "Settings",
    "SolverAdapter",
    "Timer",
    "Workspace",
    "get_adapter",
    "register",
    "registered",
    "solver_name",
    "status_map",
    "stopwatch",
]

#: Backend settings by name: an adapter's defaults updated with the caller's.
Settings = dict[str, Any]


def status_map(
    *,
    optimal: Iterable[Any] = (),
    infeasible: Iterable[Any] = (),
    unbounded: Iterable[Any] = (),
    max_iter: Iterable[Any] = (),
) -> dict[Any, str]:
    """The tmpc status of each of a backend's status codes, listed by tmpc status.

    Codes not listed mean ``"failed"``: look them up with
    ``.get(code, STATUS_FAILED)``.
    """
    groups = {
        STATUS_OPTIMAL: optimal,
        STATUS_INFEASIBLE: infeasible,
        STATUS_UNBOUNDED: unbounded,
        STATUS_MAX_ITER: max_iter,
    }
    return {code: status for status, codes in groups.items() for code in codes}


@dataclass
class RawAnswer:
    """What one backend call returned, in tmpc's conventions, before timing and naming.

    Attributes
    ----------
    status:
        One of the ``STATUS_*`` values of :mod:`tmpc.qp.solution`.
    raw_status:
        The backend's own status code or message (or the exception it raised).
    iterations:
        Iterations reported by the backend (``-1`` when it reports none).
    warm_start_used:
        True only when the backend really consumed (part of) the warm start.
    x, y, y_eq:
        The primal answer and the duals (``y >= 0`` per ``G`` row in row
        order, ``y_eq`` per ``A`` row); kept only when ``status`` is optimal.
    """

    status: str
    raw_status: Any = None
    iterations: int = -1
    warm_start_used: bool = False
    x: NDArray[np.float64] | None = None
    y: NDArray[np.float64] | None = None
    y_eq: NDArray[np.float64] | None = None

    @classmethod
    def from_error(cls, error: Exception, status: str = STATUS_FAILED) -> RawAnswer:
        """The answer to a call the backend refused with ``error`` (kept in ``raw_status``)."""
        return cls(status, f"{type(error).__name__}: {error}")


class Workspace(Protocol):
    """What :meth:`SolverAdapter.sequence` returns: raw solves of QPs sharing P, G and A."""

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Solution: ...


#: The extra an optional backend is installed with, added to its default install hint.
EXTRAS_HINT = " (or pip install 'tmpc[extras]')"
#: The class attribute that says whether a backend consumes each field of a WarmStart.
WARM_START_FLAGS = {"x": "uses_primal_start", "y": "uses_dual_start", "active": "uses_working_set"}


class SolverAdapter(ABC):
    """One backend behind the common :func:`tmpc.solvers.solve` call.

    A subclass gives these as class keywords (:meth:`__init_subclass__`).

    Class attributes
    ----------------
    name:
        The solver's name in :data:`tmpc.solvers.SOLVERS`.
    module:
        The Python module it needs (checked by :meth:`available`); ``name``
        unless given.
    install_hint:
        What to run when the module is missing; ``pip install <module>`` unless
        given (followed by :data:`EXTRAS_HINT` for a subclass declared with
        ``in_extras=True``).
    uses_primal_start, uses_dual_start, uses_working_set:
        Which parts of a :class:`WarmStart` the backend consumes (``x``, ``y``,
        ``active``); the class keyword ``consumes=("x", "active")`` sets all
        three (:data:`WARM_START_FLAGS`).
    exact_vertex:
        True for exact active-set methods: an optimal answer is the vertex of
        its active set to rounding, so it is never polished.
    exact_hot:
        True when answers from the persistent workspace are exact too (DAQP's
        are; qpOASES' hot starts can end 1e-4 off the vertex while certified).
    persistent_workspace:
        True when the adapter has a :meth:`sequence`, a workspace that
        solves a stream of QPs with the same matrices, each started from the
        previous answer (only such adapters override ``sequence``).
    detects_infeasibility:
        True when the backend itself reports infeasible and unbounded QPs.
        Otherwise a ``"failed"`` or ``"max_iter"`` answer is diagnosed by two
        small linear programs (:func:`tmpc.solvers.support.diagnosed`), whose
        time counts in ``solve_time``.
    certify_tolerances:
        Tolerances at which the solver's answers are certified by default:
        what the backend reaches reliably with :attr:`default_settings`.
        Every solver certifies all of qpbenchmark's 62 MPC problems (but its
        :attr:`conformance_exceptions`) and the named fixtures of the tests
        at the ``default`` profile (1e-6 absolute + 1e-6 relative), measured
        with the versions of ``run.json`` by ``tmpc bench solvers`` and
        ``tests/test_solvers.py``.
    conformance_exceptions:
        Problems whose answer does not certify at :attr:`certify_tolerances`,
        with the reason: qpbenchmark MPC names or the fixture names of
        ``tests/conftest.py``. The conformance tests expect these to fail (an
        exception that starts to pass is reported) and the benchmark marks them.
    default_settings:
        Backend settings tmpc uses unless the caller overrides them (tight
        tolerances, silence, a finite iteration cap), and ``time_limit``:
        seconds one backend call may run (:data:`~tmpc.solvers.limits.DEFAULT_TIME_LIMIT`
        unless the class gives its own; ``math.inf``: the iteration cap alone). A
        call that a limit stops ends ``"max_iter"``, the reason in ``raw_status``.
        A caller's key that is neither one of these nor in :meth:`backend_options`
        raises :class:`~tmpc.errors.ConfigError`.
    time_limit_option:
        The backend's own wall-time option that ``time_limit`` becomes, or
        ``None`` when the backend has none: then the iteration cap alone bounds a
        call, and ``time_limit`` only stops the adapter's retries (:meth:`Timer.expired`).
    """

    name: ClassVar[str]
    module: ClassVar[str]
    install_hint: ClassVar[str]
    uses_primal_start: ClassVar[bool] = False
    uses_dual_start: ClassVar[bool] = False
    uses_working_set: ClassVar[bool] = False
    exact_vertex: ClassVar[bool] = False
    exact_hot: ClassVar[bool] = False
    persistent_workspace: ClassVar[bool] = False
    detects_infeasibility: ClassVar[bool] = False
    certify_tolerances: ClassVar[Tolerances] = PROFILES["default"]
    conformance_exceptions: ClassVar[dict[str, str]] = {}
    default_settings: ClassVar[dict[str, Any]] = {}
    time_limit_option: ClassVar[str | None] = None

    def __init_subclass__(
        cls,
        *,
        consumes: Iterable[str] | None = None,
        in_extras: bool = False,
        **attributes: Any,
    ) -> None:
        """Set the class attributes given as class keywords (others raise ConfigError).

        ``consumes`` sets the ``uses_*`` flags; ``in_extras`` marks a backend
        of tmpc's ``extras`` extra (its default :attr:`install_hint` says so).
        """
        super().__init_subclass__()
        known = SolverAdapter.__annotations__
        unknown = sorted(set(attributes) - set(known))
        if consumes is not None:
            consumed = set(consumes)
            unknown += sorted(f"consumes={field!r}" for field in consumed - set(WARM_START_FLAGS))
            attributes.update({flag: f in consumed for f, flag in WARM_START_FLAGS.items()})
        if unknown:
            raise ConfigError(
                f"{cls.__name__}: unknown class keyword(s) {', '.join(unknown)}; a SolverAdapter "
                f"takes consumes (a subset of {', '.join(WARM_START_FLAGS)}), in_extras and its "
                f"class attributes {', '.join(known)}"
            )
        for key, value in attributes.items():
            setattr(cls, key, value)
        if TIME_LIMIT not in cls.default_settings:
            cls.default_settings = {**cls.default_settings, TIME_LIMIT: DEFAULT_TIME_LIMIT}
        if hasattr(cls, "name") and not hasattr(cls, "module"):
            cls.module = cls.name
        if hasattr(cls, "module") and not hasattr(cls, "install_hint"):
            cls.install_hint = f"pip install {cls.module}" + (EXTRAS_HINT if in_extras else "")

    @classmethod
    def available(cls) -> bool:
        """True when the backend's module imports."""
        try:
            importlib.import_module(cls.module)
        except ImportError:
            return False
        return True

    @classmethod
    def backend_options(cls) -> Collection[str]:
        """The backend's own option names that the adapter passes through (none here)."""
        return ()

    @classmethod
    def backend_settings(cls, settings: dict[str, Any]) -> tuple[Settings, float]:
        """``(settings of the backend call, time limit)``: checked, see :attr:`default_settings`."""
        return backend_settings(
            cls.name, cls.default_settings, cls.backend_options, settings, cls.time_limit_option
        )

    def solve(self, qp: QP, warm_start: WarmStart | None, settings: dict[str, Any]) -> Solution:
        """Solve ``qp`` and return a raw (uncertified) :class:`Solution`.

        Parameters
        ----------
        qp:
            The problem.
        warm_start:
            A guess, already validated against ``qp`` (:func:`tmpc.solvers.solve`
            checks it; the execution loop builds it itself); each backend uses
            what it can.
        settings:
            Overrides of :attr:`default_settings` (merged and checked here).

        Returns
        -------
        Solution
            With ``setup_time`` (converting and setting up) and ``solve_time``
            (inside the backend's solve calls, plus any failure diagnosis).
            An infeasible, unbounded or failed solve is a status, not an
            exception; a refusal of the backend is kept in ``raw_status``.
        """
        options, limit = self.backend_settings(settings)
        timer = Timer(limit)
        try:
            raw = self._call(qp, warm_start, options, timer)
        except InfeasibleProblemError as proof:  # found while converting: the backend not called
            raw = RawAnswer(STATUS_INFEASIBLE, str(proof), 0)
        return self.to_solution(qp, raw, timer)

    @abstractmethod
    def _call(self, qp: QP, warm: WarmStart | None, settings: Settings, timer: Timer) -> RawAnswer:
        """Convert ``qp``, call the backend, and translate its answer: the adapter's own part.

        Parameters
        ----------
        qp:
            The problem.
        warm:
            The caller's warm start, already checked against ``qp``.
        settings:
            :attr:`default_settings` updated with the caller's, checked, with
            ``time_limit`` as :attr:`time_limit_option` (when not ``None``).
        timer:
            Conversion and set-up run inside ``with timer.setup:``, the
            backend's solve calls inside ``with timer.solve:``.

        Returns
        -------
        RawAnswer
            For an infeasible, unbounded or failed solve too: the matching
            status, with any exception of the backend in ``raw_status``. A
            conversion that proves the QP infeasible (crossed limits,
            :func:`tmpc.solvers.support.limits_form`) may raise
            :class:`~tmpc.errors.InfeasibleProblemError` instead: its message
            becomes the ``raw_status`` of an ``"infeasible"`` answer.
        """

    @classmethod
    def to_solution(cls, qp: QP, raw: RawAnswer, timer: Timer) -> Solution:
        """The :class:`Solution` of ``raw``: timed, named, diagnosed (see the class doc)."""
        optimal = raw.status == STATUS_OPTIMAL
        solution = Solution(
            x=raw.x if optimal else None,
            y=raw.y if optimal else None,
            y_eq=raw.y_eq if optimal else None,
            status=raw.status,
            solver=cls.name,
            iterations=raw.iterations,
            setup_time=timer.setup.seconds,
            solve_time=timer.solve.seconds,
            warm_start_used=raw.warm_start_used,
            raw_status=raw.raw_status,
        )
        return solution if cls.detects_infeasibility else diagnosed(solution, qp)

    def sequence(self, settings: Settings | None = None) -> Workspace:
        """A persistent workspace for QPs sharing ``P``, ``G`` and ``A``, with ``settings``.

        Only adapters with :attr:`persistent_workspace` override this; the
        others raise :class:`~tmpc.errors.SolverNotAvailableError`.
        """
        raise SolverNotAvailableError(
            f"solver {self.name!r} has no persistent workspace (persistent_workspace is "
            "false): solve each QP with tmpc.solvers.solve, or use a backend that has one "
            "(daqp, qpoases)"
        )


_REGISTRY: dict[str, type[SolverAdapter]] = {}


def register(adapter: type[SolverAdapter]) -> type[SolverAdapter]:
    """Class decorator adding an adapter to the registry under ``adapter.name``."""
    _REGISTRY[adapter.name] = adapter
    return adapter


def registered() -> dict[str, type[SolverAdapter]]:
    """The registered adapters by name."""
    return dict(_REGISTRY)


_INSTANCES: dict[str, SolverAdapter] = {}


def solver_name(name: str) -> str:
    """The canonical (registry) spelling of a solver name: names are case-insensitive.

    ``"DAQP"`` and ``" ProxQP "`` → ``"daqp"``, ``"proxqp"``. Every lookup goes through
    here; a config that stores solver names keeps this spelling (so do results).
    """
    return name.strip().lower() if isinstance(name, str) else name


def get_adapter(name: str) -> SolverAdapter:
    """The adapter instance for ``name`` (any case), or a clear error."""
    key = solver_name(name)
    adapter = _INSTANCES.get(key)
    if adapter is not None:
        return adapter
    if key not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY))
        raise SolverNotAvailableError(f"unknown solver {name!r}; choose one of: {known}")
    cls = _REGISTRY[key]
    if not cls.available():
        raise SolverNotAvailableError(
            f"solver {key!r} needs the Python module {cls.module!r}, which is not installed: "
            f"{cls.install_hint}"
        )
    adapter = _INSTANCES[key] = cls()
    return adapter
