r"""Loading tmpc's qpOASES binding and translating QPs to and from its form.

The extension ``tmpc.solvers.qpoases_binding._qpoases`` (source ``qpoases_ext.cpp``, built by
``setup.py`` at install time) links against ``libqpOASES.so.3.2`` of
cmeel-qpoases. :func:`load_extension` loads that library from the *installed*
cmeel-qpoases first (``ctypes.CDLL``), so that the extension's soname
resolves wherever the package lives (an editable checkout has no relative path
to site-packages). The library is loaded ``RTLD_LOCAL``, not ``RTLD_GLOBAL``:
libqpOASES exports its own naive ``dgemm_``/``dpotrf_`` (LAPACK/BLAS
replacements), and loaded globally they take over the BLAS calls of libraries
imported later (checked with ``LD_DEBUG=bindings``: cvxopt's ``blas``,
``base`` and ``lapack`` modules then bind ``dgemm_``/``dpotrf_`` to
libqpOASES instead of their OpenBLAS).

qpOASES solves

.. math::

    \min_x \tfrac12 x^\top H x + g^\top x \quad\text{s.t.}\quad
    lb \le x \le ub,\; lbA \le A x \le ubA .

:func:`to_qpoases` merges tmpc's one-sided rows with
:func:`tmpc.qp.twosided.to_two_sided` (simple bounds, two-sided general
rows), appends equality rows as ``lbA = ubA = b`` and replaces ``±inf`` by
``±INFTY`` (1e20). qpOASES' duals satisfy ``H x + g = y_bounds + Aᵀ y_rows``
(positive at an active *lower* limit); :func:`tmpc_duals` negates them into
tmpc's signed convention (positive when the upper side binds) and maps them to
one ``y >= 0`` per one-sided row.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError, SolverNotAvailableError
from tmpc.qp.program import QP
from tmpc.qp.solution import (
    STATUS_FAILED,
    STATUS_INFEASIBLE,
    STATUS_MAX_ITER,
    STATUS_OPTIMAL,
    STATUS_UNBOUNDED,
)
from tmpc.qp.twosided import TwoSidedForm, to_two_sided

__all__ = [
    "EXTENSION",
    "INSTALL_HINT",
    "QPOASES_INFTY",
    "RUN_SETTINGS",
    "QpoasesData",
    "build_options",
    "dual_start",
    "find_runtime_library",
    "guessed_statuses",
    "hotstart_limits",
    "load_extension",
    "stale_duals",
    "status_of",
    "tmpc_duals",
    "to_qpoases",
]

EXTENSION = "tmpc.solvers.qpoases_binding._qpoases"
LIBRARY = "libqpOASES.so.3.2"
#: qpOASES' infinity (``qpOASES::INFTY``): limits beyond it count as absent.
QPOASES_INFTY = 1e20
INSTALL_HINT = (
    "reinstall tmpc so that its qpOASES binding is compiled against cmeel-qpoases "
    '(`pip install -e ".[dev]"` in the repository; it needs a C++17 compiler)'
)
#: Settings of the adapter that are not fields of qpOASES' ``Options``.
RUN_SETTINGS = ("preset", "max_wsr", "max_cpu_time", "use_qproblemb", "unregularised_fallback")
FloatArray = NDArray[np.float64]

_extension: ModuleType | None = None


def find_runtime_library() -> Path | None:
    """``libqpOASES.so.3.2`` of the installed cmeel-qpoases, or ``None``."""
    candidates = []
    try:
        dist = metadata.distribution("cmeel-qpoases")
        candidates.append(Path(str(dist.locate_file(f"cmeel.prefix/lib/{LIBRARY}"))))
    except metadata.PackageNotFoundError:
        pass
    candidates += [Path(entry) / "cmeel.prefix" / "lib" / LIBRARY for entry in sys.path if entry]
    return next((path for path in candidates if path.is_file()), None)


def load_extension() -> ModuleType:
    """The compiled binding, its qpOASES library loaded first; a clear error otherwise."""
    global _extension
    if _extension is not None:
        return _extension
    library = find_runtime_library()
    if library is not None:
        try:
            ctypes.CDLL(str(library), mode=os.RTLD_LOCAL)
        except OSError as error:
            raise SolverNotAvailableError(
                f"qpOASES' library {library} exists but does not load ({error}); reinstall it "
                "with `pip install --force-reinstall cmeel-qpoases==3.2.2`"
            ) from error
    try:
        _extension = importlib.import_module(EXTENSION)
    except ImportError as error:
        where = "" if library is not None else f" (and no {LIBRARY} of cmeel-qpoases was found)"
        raise SolverNotAvailableError(
            f"tmpc's qpOASES binding {EXTENSION} cannot be imported: {error}{where}; {INSTALL_HINT}"
        ) from error
    return _extension


@dataclass(frozen=True, eq=False)
class QpoasesData:
    """A QP in qpOASES' form, and how its rows map back to tmpc's.

    Attributes
    ----------
    H, g:
        ``(n, n)`` Hessian and ``(n,)`` gradient.
    A:
        ``(nC, n)`` general rows (two-sided rows, then equalities); ``None`` when ``nC = 0``.
    lb, ub:
        ``(n,)`` simple bounds, ``±INFTY`` where absent; ``None`` when no row is a bound.
    lbA, ubA:
        ``(nC,)`` limits of the general rows (equalities: ``lbA = ubA = b``), or ``None``.
    form:
        The two-sided form the data came from (maps duals back to rows).
    n_eq:
        Number of equality rows: the last ``n_eq`` general rows.
    """

    H: FloatArray
    g: FloatArray
    A: FloatArray | None
    lb: FloatArray | None
    ub: FloatArray | None
    lbA: FloatArray | None  # noqa: N815 (qpOASES names)
    ubA: FloatArray | None  # noqa: N815
    form: TwoSidedForm
    n_eq: int

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    @property
    def nC(self) -> int:
        """Number of general rows qpOASES sees (two-sided and equality)."""
        return 0 if self.A is None else self.A.shape[0]

    def problem(self) -> dict[str, Any]:
        """Keyword arguments ``H, g, A, lb, ub, lbA, ubA`` of ``Solver.init``."""
        names = ("H", "g", "A", "lb", "ub", "lbA", "ubA")
        return {name: getattr(self, name) for name in names}


def _clip(values: FloatArray) -> FloatArray:
    return np.clip(values, -QPOASES_INFTY, QPOASES_INFTY)


def to_qpoases(qp: QP) -> QpoasesData:
    """``qp`` as qpOASES data: simple bounds, two-sided rows, then equality rows."""
    form = to_two_sided(qp)
    rows, lower, upper = [form.C], [form.l], [form.u]
    if qp.p:
        assert qp.A is not None and qp.b is not None
        rows.append(qp.A)
        lower.append(qp.b)
        upper.append(qp.b)
    A = np.ascontiguousarray(np.vstack(rows)) if form.n_general + qp.p else None
    bounded = form.n_bounds > 0
    return QpoasesData(
        H=np.ascontiguousarray(qp.P),
        g=np.ascontiguousarray(qp.q),
        A=A,
        lb=_clip(form.lb) if bounded else None,
        ub=_clip(form.ub) if bounded else None,
        lbA=_clip(np.concatenate(lower)) if A is not None else None,
        ubA=_clip(np.concatenate(upper)) if A is not None else None,
        form=form,
        n_eq=qp.p,
    )


def hotstart_limits(data: QpoasesData, h: FloatArray, b: FloatArray | None) -> dict[str, Any]:
    """``lb, ub, lbA, ubA`` for new right-hand sides ``h``, ``b`` of the same rows.

    A one-sided row is ``side · scale · (constraint row) <= h``, so its limit on
    its constraint is ``side · h / scale``: the upper one for ``side = +1``,
    the lower one otherwise.
    """
    form = data.form
    count = form.n_bounds + form.n_general
    lower = np.full(count, -QPOASES_INFTY)
    upper = np.full(count, QPOASES_INFTY)
    value = _clip(form.side * h / form.scale)
    is_upper = form.side > 0
    upper[form.constraint[is_upper]] = value[is_upper]
    lower[form.constraint[~is_upper]] = value[~is_upper]
    nb = form.n_bounds
    limits: dict[str, Any] = {"lb": None, "ub": None, "lbA": None, "ubA": None}
    if nb:
        limits.update(lb=lower[:nb], ub=upper[:nb])
    if data.A is not None:
        eq = np.zeros(0) if b is None else b
        limits.update(lbA=np.concatenate([lower[nb:], eq]), ubA=np.concatenate([upper[nb:], eq]))
    return limits


def guessed_statuses(data: QpoasesData, active: NDArray[np.bool_]) -> dict[str, Any]:
    """``bounds``/``constraints`` statuses (-1 lower, +1 upper, 0 inactive) of ``Solver.init``.

    The rows of ``active`` go through :meth:`TwoSidedForm.working_set`;
    equality rows are always guessed active.
    """
    status = data.form.working_set(active).astype(np.int32)
    nb = data.form.n_bounds
    bounds = status[:nb] if nb else np.zeros(data.n, dtype=np.int32)
    constraints = np.concatenate([status[nb:], np.full(data.n_eq, -1, dtype=np.int32)])
    return {"bounds": bounds, "constraints": constraints if data.A is not None else None}


def dual_start(
    data: QpoasesData, y_rows: FloatArray, guess: dict[str, Any] | None = None
) -> FloatArray:
    """qpOASES' ``y`` (bounds, then general rows) from tmpc's row duals ``y >= 0``.

    With a guessed working set ``guess`` (from :func:`guessed_statuses`), the
    duals of constraints outside it, or of the wrong sign for the guessed side,
    are dropped: ``QProblem::init`` assumes a consistent start.
    """
    form = data.form
    signed = np.zeros(form.n_bounds + form.n_general)
    np.add.at(signed, form.constraint, y_rows * form.side * form.scale)
    nb = form.n_bounds
    y_bounds = signed[:nb] if nb else np.zeros(data.n)
    y0 = np.concatenate([y_bounds, signed[nb:], np.zeros(data.n_eq)])
    if guess is not None:
        parts = [guess["bounds"]] + ([guess["constraints"]] if data.A is not None else [])
        y0 = np.where(np.concatenate(parts) * y0 > 0, y0, 0.0)
    return -y0  # qpOASES' sign: positive at an active lower limit


def tmpc_duals(data: QpoasesData, y: FloatArray) -> tuple[FloatArray, FloatArray | None]:
    """``(y, y_eq)`` in tmpc's convention from qpOASES' dual vector ``y``."""
    signed = -np.asarray(y, dtype=float)  # positive when the upper side binds
    n, nb, ng = data.n, data.form.n_bounds, data.form.n_general
    per_constraint = np.concatenate([signed[:nb], signed[n : n + ng]])
    y_eq = signed[n + ng :].copy() if data.n_eq else None
    return data.form.row_duals(per_constraint), y_eq


def stale_duals(result: Any) -> int:
    """Number of nonzero duals outside qpOASES' final working set.

    qpOASES only updates the duals of its working set. A dual start on a row it
    never admits (an all-zero row, a linearly dependent one) stays in ``y`` as
    it was given; started from zero, such entries stay exactly zero.
    """
    return int(
        np.count_nonzero((np.asarray(result.working_set) == 0) & (np.asarray(result.y) != 0))
    )


def status_of(result: Any) -> str:
    """tmpc's status of a binding ``Result``."""
    ext = load_extension()
    code = result.return_value
    if code == ext.SUCCESSFUL_RETURN and result.solved:
        return STATUS_OPTIMAL
    infeasible = (ext.RET_INIT_FAILED_INFEASIBILITY, ext.RET_HOTSTART_STOPPED_INFEASIBILITY)
    if result.infeasible or code in infeasible:
        return STATUS_INFEASIBLE
    unbounded = (ext.RET_INIT_FAILED_UNBOUNDEDNESS, ext.RET_HOTSTART_STOPPED_UNBOUNDEDNESS)
    if result.unbounded or code in unbounded:
        return STATUS_UNBOUNDED
    if code == ext.RET_MAX_NWSR_REACHED:
        return STATUS_MAX_ITER
    return STATUS_FAILED


_options_cache: dict[tuple[Any, ...], Any] = {}


def build_options(settings: dict[str, Any]) -> Any:
    """qpOASES ``Options``: the ``preset``, then every other setting as an option field.

    Raises :class:`~tmpc.errors.ConfigError` for an unknown preset or field.
    """
    ext = load_extension()
    fields = {k: v for k, v in settings.items() if k not in RUN_SETTINGS}
    preset = settings.get("preset", "mpc")
    key = (preset, *sorted(fields.items()))
    cached = _options_cache.get(key)
    if cached is not None:
        return cached
    try:
        options = ext.Options(preset)
    except ValueError as error:
        raise ConfigError(f"qpoases setting 'preset': {error}") from error
    for name, value in fields.items():
        if name.startswith("_") or not hasattr(options, name):
            known = ", ".join(sorted(n for n in dir(options) if not n.startswith("_")))
            raise ConfigError(
                f"unknown qpoases setting {name!r}: use one of {', '.join(RUN_SETTINGS)} "
                f"or a qpOASES option ({known})"
            )
        try:
            setattr(options, name, value)
        except TypeError as error:
            raise ConfigError(f"qpoases option {name!r}={value!r}: {error}") from error
    _options_cache[key] = options
    return options


def max_wsr(settings: dict[str, Any], n: int, n_c: int) -> int:
    """Working-set recalculation limit: ``settings["max_wsr"]``, or ``10 (n + nC) + 100``."""
    value = settings.get("max_wsr")
    return 10 * (n + n_c) + 100 if value is None else int(value)
