r"""The exact optimum of a parametric QP on *any* working set: a range-space solve.

For the family :math:`\min_z \tfrac12 z^\top P z + q(θ)^\top z` s.t. :math:`G z \le h(θ)`
of a :class:`~tmpc.qp.parametric.ParametricQP` (``P`` positive definite, no equality
rows), holding a working set :math:`W` of rows as equalities (the paper's Lemma 2)
gives, with everything that does not depend on θ or W computed once,

.. math::

    z_u(θ) = -P^{-1} q(θ), \qquad s_u(θ) = h(θ) - G z_u(θ), \qquad
    M = P^{-1} G^\top, \qquad S = G P^{-1} G^\top,

    S_{WW}\, λ_W = -s_{u,W}(θ), \qquad z = z_u - M_{:,W}\, λ_W, \qquad y_W = λ_W,\; y_{\bar W} = 0.

Per instance this is one ``|W| × |W|`` Cholesky solve and a few matrix–vector
products. The answer is then **certified** against the QP at θ with the full KKT
certificate (:func:`tmpc.qp.certificate.certify`'s residuals at the ``exact``
profile: primal feasibility of every row, stationarity, dual sign,
complementarity, duality gap). When it fails, up to ``max_rounds`` repair rounds
move the set like a primal–dual active-set step (rows with a negative multiplier
leave, violated rows join) and certify again. Dependent or nearly dependent rows
(a Cholesky pivot of ``S_WW`` below :data:`PIVOT_TOLERANCE` times its diagonal
entry) reject the candidate: the kernel never returns an uncertified point.

:class:`RangeSpaceKernel` runs the compiled kernel (``tmpc.qp._kernels.RangeSpace``,
``range_space_ext.cpp``) or, when it is not built, the NumPy reference
(:class:`tmpc.qp.range_space_ref.RangeSpaceReference`, which the tests compare it
with). Its outputs live in preallocated buffers, exposed as read-only NumPy
views that each call overwrites. It also keeps the last accepted working set, so
that a closed loop can try the previous step's set **shifted by one stage**
(:func:`shift_map`) before anything else.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError, InvalidProblemError
from tmpc.qp.certificate import Certificate, certificate_from_residuals
from tmpc.qp.kernels import compiled
from tmpc.qp.range_space_data import (
    MAX_REPAIR_ROUNDS,
    PIVOT_TOLERANCE,
    SPARSE_DENSITY,
    Candidate,
    Failure,
    RangeSpaceData,
    StepCode,
    shift_map,
)

__all__ = [
    "MAX_REPAIR_ROUNDS",
    "PIVOT_TOLERANCE",
    "Candidate",
    "Failure",
    "RangeSpaceData",
    "RangeSpaceKernel",
    "StepCode",
    "shift_map",
]

FloatArray = NDArray[np.float64]


class RangeSpaceKernel:
    """The range-space kernel for one QP family, compiled or NumPy, with its output views.

    Each solving method takes θ (shape ``(d,)``, finite) and a candidate set, and
    returns an ``int``: for :meth:`solve` the repair rounds used (``>= 0``) or a
    :class:`Failure` code (``< 0``); for :meth:`step` the :class:`Candidate` that
    answered or ``-1``. After a success, :attr:`z`, :attr:`y`, :attr:`slack` and
    :attr:`active` (the accepted working set, which the next :meth:`step` shifts)
    hold the certified answer; :attr:`candidate` and :attr:`rounds` say how it
    was found, :meth:`certificate` gives its :class:`Certificate`. The views are
    overwritten by the next call: copy what must be kept.

    Parameters
    ----------
    data:
        The precomputed :class:`RangeSpaceData`.
    max_rounds:
        Repair rounds per candidate (:data:`MAX_REPAIR_ROUNDS`).
    backend:
        ``"auto"`` (compiled when built), ``"compiled"`` or ``"numpy"``.
    """

    def __init__(
        self, data: RangeSpaceData, max_rounds: int = MAX_REPAIR_ROUNDS, backend: str = "auto"
    ) -> None:
        if isinstance(max_rounds, bool) or not isinstance(max_rounds, int) or max_rounds < 0:
            raise InvalidProblemError(
                f"max_rounds must be an integer >= 0 (repair rounds per candidate), got "
                f"{max_rounds!r}"
            )
        self.data = data
        self.n, self.m, self.d = data.n, data.m, data.d
        kernels = compiled()
        if backend == "auto":
            backend = "compiled" if kernels is not None else "numpy"
        if backend == "compiled":
            if kernels is None:
                raise InvalidProblemError(
                    "the compiled kernels (tmpc.qp._kernels) are not built; run `pip install "
                    "-e .` in the repository, or use backend='numpy'"
                )
            self.native: Any = kernels.RangeSpace(
                data.arrays(), data.tolerance_tuple(), PIVOT_TOLERANCE, max_rounds,
                SPARSE_DENSITY,
            )  # fmt: skip
        elif backend == "numpy":
            from tmpc.qp.range_space_ref import RangeSpaceReference  # NumPy: only when needed

            self.native = RangeSpaceReference(data, max_rounds)
        else:
            raise InvalidProblemError(
                f"unknown kernel backend {backend!r}; use 'auto', 'compiled' or 'numpy'"
            )
        self.backend = backend
        native = self.native
        #: Read-only views of the kernel's buffers (see the class docstring).
        self.z: FloatArray = _read_only(native.z)
        self.y: FloatArray = _read_only(native.y)
        self.slack: FloatArray = _read_only(native.slack)
        self.active: NDArray[np.bool_] = _read_only(native.active)
        self.probabilities: FloatArray = _read_only(native.probabilities)
        #: The Farkas ray of the last ``INFEASIBLE`` outcome (r ≥ 0, Gᵀr = 0, hᵀr < 0).
        self.ray: FloatArray = _read_only(native.ray)
        self._values: FloatArray = native.values

    def solve(
        self, theta: ArrayLike, working: ArrayLike, candidate: int = Candidate.FALLBACK
    ) -> int:
        """Solve and certify on the rows ``working`` (``(m,)`` booleans); rounds or a Failure."""
        try:
            return int(self.native.solve_mask(theta, working, int(candidate)))
        except (ValueError, TypeError) as error:
            raise self._input_error(theta, working, error) from None

    def solve_probabilities(
        self, theta: ArrayLike, probabilities: ArrayLike, threshold: float, candidate: int
    ) -> int:
        """:meth:`solve` on the rows with ``probabilities >= threshold``."""
        try:
            return int(
                self.native.solve_probabilities(theta, probabilities, threshold, int(candidate))
            )
        except (ValueError, TypeError) as error:
            raise self._input_error(theta, probabilities, error) from None

    def solve_complete(
        self, theta: ArrayLike, working: ArrayLike, candidate: int = Candidate.ACTIVE_SET
    ) -> int:
        """The dual active-set method (:mod:`tmpc.qp.dual_active_set`) from the rows
        ``working``, its answer certified: the iterations (``>= 0``) or a :class:`Failure`
        (``INFEASIBLE``: :attr:`ray` is the Farkas ray). The answer's :attr:`candidate` is
        ``candidate`` when ``working`` was right, else ``ACTIVE_SET``."""
        try:
            return int(self.native.solve_complete(theta, working, int(candidate)))
        except (ValueError, TypeError) as error:
            raise self._input_error(theta, working, error) from None

    def step(
        self, theta: ArrayLike, use_previous: bool, threshold: float, complete: bool = True
    ) -> int:
        """The previous set shifted (when kept and ``use_previous``), then the forward's
        prediction (when :meth:`set_forward` gave one), each solved and certified as it
        is; then the dual active-set method from the prediction (or the shifted previous
        set, or no row) unless ``complete`` is false: the :class:`Candidate`, or a
        :class:`StepCode`."""
        try:
            return int(self.native.step(theta, use_previous, threshold, complete))
        except (ValueError, TypeError) as error:
            raise self._input_error(theta, None, error) from None

    def set_forward(self, forward: Any) -> None:
        """The predictor :meth:`step` runs after the previous set: for the compiled kernel
        a ``tmpc.learn._forward.Forward``, for NumPy a callable θ ↦ probabilities."""
        self.native.set_forward(forward)

    def reset(self) -> None:
        """Forget the previous set (a new episode)."""
        self.native.reset()

    @property
    def candidate(self) -> Candidate:
        """The candidate of the last accepted answer."""
        return Candidate(self.native.candidate)

    @property
    def rounds(self) -> int:
        """Repair rounds, or active-set iterations (rows added or dropped), of the last
        accepted answer."""
        return int(self.native.rounds)

    @property
    def max_iterations(self) -> int:
        """The active-set method's iteration cap (``4 (m + n) + 100`` by default)."""
        return int(self.native.max_iterations)

    @max_iterations.setter
    def max_iterations(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidProblemError(f"max_iterations must be an integer >= 1, got {value!r}")
        self.native.max_iterations = value

    @property
    def has_previous(self) -> bool:
        """True when an accepted set is kept for the next :meth:`step`."""
        return bool(self.native.has_previous)

    def certificate(self) -> Certificate:
        """The :class:`Certificate` of the last accepted answer (copies of its arrays)."""
        values = (self.slack.copy(), *(float(v) for v in self._values))
        return certificate_from_residuals(values, self.y.copy(), self.data.tolerances)

    def _input_error(
        self, theta: ArrayLike, other: ArrayLike | None, error: Exception
    ) -> Exception:
        """The tmpc error for a rejected input: θ's shape or finiteness, or the set's size."""
        array = np.asarray(theta, dtype=object)
        if array.shape != (self.d,):
            name = self.data.qp.name
            return InvalidParameterError(
                f"θ has shape {array.shape}, but the QP {name!r} takes θ of shape ({self.d},): "
                f"is it the θ of another robot or MPC than {name}? (robot.theta(state) builds it)"
            )
        if other is not None and np.shape(other) != (self.m,):
            return InvalidParameterError(
                f"the working set has shape {np.shape(other)}; expected ({self.m},), one entry "
                "per inequality row"
            )
        return InvalidParameterError(f"range-space kernel: {error}")


def _read_only(view: NDArray[Any]) -> NDArray[Any]:
    out = view.view()
    out.flags.writeable = False
    return out
