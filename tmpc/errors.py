"""The exception hierarchy of tmpc.

Every error tmpc raises on purpose derives from :class:`TmpcError`, and every
message says what is wrong *and* what to do next. Subclasses also derive from
the closest built-in (``ValueError``, ``FileNotFoundError``, ...) so that
generic handlers keep working.

::

    TmpcError
    ├── InvalidProblemError (ValueError)      wrong shapes, NaN/inf, bad P
    │   └── NonConvexError                    P not symmetric positive semidefinite
    ├── InvalidParameterError (ValueError)    θ of the wrong shape or not finite
    ├── ConfigError (ValueError)              unknown field, wrong type, bad value
    ├── DataNotFoundError (FileNotFoundError) reference data or dataset missing
    ├── CorruptDataError (ValueError)         dataset file truncated, altered, unreadable
    ├── CheckpointError (ValueError)          corrupt model file, other robot
    ├── NotebookError (RuntimeError)          a notebook cell failed, or unfit outputs
    ├── SolverError (RuntimeError)
    │   ├── SolverNotAvailableError           unknown or uninstalled solver
    │   ├── SolverFailedError                 crash, no answer, uncertified answer
    │   ├── InfeasibleProblemError            the QP has no feasible point
    │   └── UnboundedProblemError             the objective is unbounded below
    └── KKTError (RuntimeError)
        ├── SingularKKTError                  active rows dependent / ill-conditioned
        └── WrongActiveSetError               multipliers of the wrong sign
"""

from __future__ import annotations


class TmpcError(Exception):
    """Base class of every error raised by tmpc on purpose."""


class InvalidProblemError(TmpcError, ValueError):
    """A QP's data is malformed: wrong shapes, NaN or infinite entries."""


class NonConvexError(InvalidProblemError):
    """The Hessian ``P`` is not symmetric positive semidefinite."""


class InvalidParameterError(TmpcError, ValueError):
    """A parameter vector θ has the wrong shape or non-finite entries."""


class ConfigError(TmpcError, ValueError):
    """A configuration field is unknown, of the wrong type, or out of range."""


class DataNotFoundError(TmpcError, FileNotFoundError):
    """Reference data, a dataset or a trained model is missing."""


class CorruptDataError(TmpcError, ValueError):
    """A dataset file is truncated, altered since it was written, or unreadable.

    Raised by :mod:`tmpc.datasets.store` when a chunk fails its checksum or is
    not a readable archive, and when ``dataset.json`` or a chunk log is not
    what ``tmpc data`` wrote. The message names the file and how to regenerate
    it.

    Attributes
    ----------
    path:
        The file at fault (``None`` when not one file).
    reason:
        What is wrong with it, without the remedy (``None`` when not given);
        what ``tmpc data`` reports when it regenerates the file on resume.
    """

    def __init__(self, message: str, path: str | None = None, reason: str | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.reason = reason


class CheckpointError(TmpcError, ValueError):
    """A checkpoint is corrupt, or was trained for another robot or dataset."""


class SolverError(TmpcError, RuntimeError):
    """Base class of solver failures."""


class SolverNotAvailableError(SolverError):
    """The solver name is unknown, or its Python package is not installed."""


class SolverFailedError(SolverError):
    """The solver crashed, returned no answer, or its answer failed certification."""


class InfeasibleProblemError(SolverError):
    """The QP has no feasible point (the solver certified primal infeasibility)."""


class UnboundedProblemError(SolverError):
    """The QP objective is unbounded below (dual infeasible)."""


class KKTError(TmpcError, RuntimeError):
    """Base class of failures of the analytic KKT solve (paper Lemma 2)."""


class SingularKKTError(KKTError):
    """The KKT matrix is singular or too ill-conditioned to trust."""


class WrongActiveSetError(KKTError):
    """The guessed active set is not optimal: some multiplier has the wrong sign."""


class NotebookError(TmpcError, RuntimeError):
    """A notebook failed to run, or its outputs are not fit to commit (names notebook and cell)."""
