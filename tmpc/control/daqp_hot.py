r"""DAQP hot from its previous workspace, with the vectors of θ from precomputed maps.

The step controller's last candidate (:mod:`tmpc.control.step`): one persistent
``daqp.Model`` set up once for the robot's QP in DAQP's two-sided form
(:func:`tmpc.qp.twosided.to_two_sided`), and per call

.. math::

    [f;\ b_\text{upper};\ b_\text{lower}] = c + K θ

(one matrix–vector product: ``f = q(θ)``, each limit ``± h_r(θ) / scale_r`` of the
row ``r`` that sets it, ``±1e30`` where a constraint has no such side), then
``update`` and ``solve`` from the working set the previous solve left — the loop a
practitioner writes around DAQP, without building a :class:`~tmpc.qp.program.QP`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import ConfigError
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.twosided import to_two_sided
from tmpc.solvers.daqp_ import DaqpAdapter, daqp_arrays, working_set_sense

__all__ = ["HotDaqp", "daqp_vector_map"]

FloatArray = NDArray[np.float64]
#: DAQP's exit flags of an optimal answer.
_OPTIMAL_FLAGS = (1, 2)


def daqp_vector_map(parametric: ParametricQP) -> tuple[FloatArray, FloatArray]:
    """``(c, K)`` with ``c + K θ = [f; bupper; blower]``, DAQP's vectors of the QP at θ.

    Built from the adapter's own conversion (:func:`~tmpc.solvers.daqp_.daqp_arrays` of
    the two-sided form) at θ = 0 and at the unit vectors — the map is affine, the
    two-sided structure depending on ``G`` alone — and checked at a random θ.
    """
    d = parametric.n_params

    def stacked(theta: FloatArray) -> FloatArray:
        qp = parametric.instantiate(theta)
        _, bupper, blower, _ = daqp_arrays(qp, to_two_sided(qp))
        return np.concatenate([qp.q, bupper, blower])

    offset = stacked(np.zeros(d))
    matrix = np.column_stack([stacked(e) - offset for e in np.eye(d)]) if d else np.zeros((0, 0))
    probe = np.random.default_rng(0).uniform(-1.0, 1.0, d)
    if not np.allclose(offset + matrix @ probe, stacked(probe), rtol=1e-9, atol=1e-9):
        raise ConfigError(
            f"{parametric.name}: DAQP's limits are not one affine map of θ (several rows set "
            "one limit); solve with tmpc.solvers.solve(qp, 'daqp') instead"
        )
    return np.ascontiguousarray(offset), np.ascontiguousarray(matrix)


class HotDaqp:
    """DAQP on the full QP at θ from a persistent workspace (see the module docstring).

    Parameters
    ----------
    qp:
        The robot's parametric QP (no equality rows).
    settings:
        Overrides of :attr:`DaqpAdapter.default_settings` (checked by the adapter;
        ``time_limit`` becomes DAQP's own).
    """

    def __init__(self, qp: ParametricQP, settings: dict[str, Any] | None = None) -> None:
        import daqp

        if qp.A is not None:
            raise ConfigError(f"{qp.name}: the hot DAQP fallback takes QPs without equality rows")
        self.qp = qp
        self.settings, _ = DaqpAdapter.backend_settings(settings or {})
        base = qp.instantiate(np.zeros(qp.n_params))
        self.form = to_two_sided(base)
        A, _, _, self._sense = daqp_arrays(base, self.form)
        self._A = np.ascontiguousarray(A)
        self._P = np.ascontiguousarray(qp.P)
        self._offset, self._matrix = daqp_vector_map(qp)
        self._model: Any = daqp.Model()
        self._ready = False

    def solve(
        self, theta: FloatArray, start: NDArray[np.bool_] | None = None
    ) -> tuple[FloatArray, FloatArray] | None:
        """``(x, y)`` (one ``y >= 0`` per row) of DAQP's optimal answer at θ, or ``None``.

        Without ``start``, hot from the previous workspace; a hot solve that does not end
        optimal is retried once from a fresh setup (a workspace left by an infeasible
        instance must not decide the next one). With ``start`` (``(m,)`` rows), from a
        fresh setup whose initial working set is ``start`` (DAQP's ``sense`` flags), never
        from the workspace of an earlier step.
        """
        values = self._offset + self._matrix @ theta
        n, k = self.qp.n, (values.size - self.qp.n) // 2
        f, bupper, blower = values[:n], values[n : n + k], values[n + k :]
        model = self._model
        sense = self._sense
        if start is not None:
            self._ready = False
            sense = working_set_sense(self.form, self._sense, np.asarray(start, dtype=bool))
        if self._ready:
            model.update(f=f, bupper=bupper, blower=blower)
            x, _, flag, info = model.solve()
            if flag in _OPTIMAL_FLAGS:
                return np.asarray(x, dtype=float), self.form.row_duals(np.asarray(info["lam"]))
        self._ready = model.setup(self._P, f, self._A, bupper, blower, sense)[0] >= 0
        model.settings = {**model.settings, **self.settings}
        if not self._ready:
            return None
        x, _, flag, info = model.solve()
        if flag not in _OPTIMAL_FLAGS:
            self._ready = False
            return None
        return np.asarray(x, dtype=float), self.form.row_duals(np.asarray(info["lam"]))
