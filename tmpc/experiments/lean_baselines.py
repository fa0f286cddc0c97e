"""The loops a practitioner writes around a QP solver, for the step benchmark.

Each baseline solves the full MPC QP at θ with one call, ``solve(θ)``, and keeps
what it needs to check the answer afterwards (never inside the timed call):

``daqp_lean_hot`` (:class:`LeanDaqp`, ``hot=True``)
    a persistent ``daqp.Model`` set up once; the maps θ ↦ (f, bupper, blower)
    precomputed as one affine map (a NumPy matmul); per call ``update`` the
    vectors and ``solve``, starting from the working set the previous call left.
``daqp_lean_cold`` (:class:`LeanDaqp`, ``hot=False``)
    the same maps, then a fresh ``daqp.solve`` per call (``H`` factored every time).
``daqp_hot`` / ``qpoases_hot`` (:class:`AdapterHot`)
    tmpc's own adapters' persistent workspaces (``adapter.sequence``): the QP is
    instantiated for θ and handed to DAQP's ``Model`` / qpOASES' ``hotstart``.
``tinympc`` (:class:`TinyMpcHover`, Crazyflie only, when ``import tinympc`` works)
    TinyMPC's ADMM on the same hover problem (dynamics, weights, limits, horizon),
    at tolerance 1e-3, warm-started by TinyMPC itself from its previous solve. Its
    terminal cost is TinyMPC's own (the Riccati cost-to-go of ``Q + ρI, R + ρI``),
    and ADMM answers are not certified: its rows say ``certified = False`` and
    report its distance to the exact optimum.

Every solver uses tmpc's DAQP settings (:attr:`DaqpAdapter.default_settings`), so
that its answers are checked at the same certificate as tmpc's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.control.daqp_hot import daqp_vector_map
from tmpc.errors import ConfigError
from tmpc.qp.certificate import PROFILES, certify
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.twosided import to_two_sided
from tmpc.solvers import get_adapter
from tmpc.solvers.daqp_ import DaqpAdapter, daqp_arrays

__all__ = ["AdapterHot", "Checked", "LeanDaqp", "TinyMpcHover", "relative_dz", "tinympc_available"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Checked:
    """One answer of a benchmarked method, checked after its timing.

    Attributes
    ----------
    certified:
        True when the answer's KKT certificate holds (tmpc's ``default`` profile).
    dz:
        ``max |z − z*| / max(1, max |z*|)`` against the exact optimum (``inf`` without z).
    candidate:
        What answered (tmpc: the candidate's name; a baseline: its method name).
    iterations:
        Solver iterations (``-1`` when unknown).
    """

    certified: bool
    dz: float
    candidate: str
    iterations: int = -1


def relative_dz(z: FloatArray | None, z_star: FloatArray) -> float:
    """``max |z − z*| / max(1, max |z*|)``; ``inf`` when there is no ``z``."""
    if z is None or not np.all(np.isfinite(z)):
        return float("inf")
    return float(np.max(np.abs(z - z_star)) / max(1.0, float(np.max(np.abs(z_star)))))


class LeanDaqp:
    """DAQP as a practitioner runs it in an MPC loop (see the module docstring).

    Parameters
    ----------
    parametric:
        The robot's parametric QP.
    hot:
        One persistent ``daqp.Model``, updated per call (True), or ``daqp.solve`` per call.
    """

    def __init__(self, parametric: ParametricQP, hot: bool = True) -> None:
        import daqp

        self.parametric = parametric
        self.hot = hot
        self.settings = dict(DaqpAdapter.default_settings)
        qp = parametric.instantiate(np.zeros(parametric.n_params))
        self._form = to_two_sided(qp)
        self._A, _, _, self._sense = daqp_arrays(qp, self._form)
        self._A = np.ascontiguousarray(self._A)
        self._offset, self._matrix = daqp_vector_map(parametric)
        self._n, self._s = parametric.n, (self._offset.size - parametric.n) // 2
        self._P = np.ascontiguousarray(parametric.P)
        self._model: Any = daqp.Model() if hot else None
        self._ready = False
        self._solve = daqp.solve

    def _vectors(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        values = self._offset + self._matrix @ theta
        n, s = self._n, self._s
        return values[:n], values[n : n + s], values[n + s :]

    def solve(self, theta: FloatArray) -> tuple[Any, int, dict[str, Any]]:
        """``(x, exitflag, info)`` of DAQP at θ (a failed hot solve is retried from a new setup)."""
        f, bupper, blower = self._vectors(theta)
        if not self.hot:
            x, _, flag, info = self._solve(
                self._P, f, self._A, bupper, blower, self._sense, **self.settings
            )
            return x, flag, info
        model = self._model
        if self._ready:
            model.update(f=f, bupper=bupper, blower=blower)
            x, _, flag, info = model.solve()
            if flag >= 1:
                return x, flag, info
        model.setup(self._P, f, self._A, bupper, blower, self._sense)
        model.settings = self.settings
        x, _, flag, info = model.solve()
        self._ready = flag >= 1
        return x, flag, info

    def check(self, theta: FloatArray, answer: Any, z_star: FloatArray) -> Checked:
        """Certify ``solve``'s answer for the QP at θ and measure it against ``z_star``."""
        x, flag, info = answer
        if flag < 1:
            return Checked(False, float("inf"), "", int(info.get("iterations", -1)))
        qp = self.parametric.instantiate(theta)
        lam = np.asarray(info["lam"], dtype=float)
        y = self._form.row_duals(lam)
        y_eq = lam[lam.size - qp.p :] if qp.p else None
        certificate = certify(qp, x, y, PROFILES["default"], y_eq=y_eq)
        z = np.asarray(x, dtype=float)
        return Checked(certificate.optimal, relative_dz(z, z_star), "", int(info["iterations"]))


class AdapterHot:
    """A tmpc adapter's persistent workspace (``daqp`` or ``qpoases``): QP built per call."""

    def __init__(self, parametric: ParametricQP, solver: str) -> None:
        adapter = get_adapter(solver)
        if not adapter.persistent_workspace:
            raise ConfigError(f"{solver} has no persistent workspace: use daqp or qpoases")
        self.parametric = parametric
        self._sequence = adapter.sequence(adapter.default_settings)

    def solve(self, theta: FloatArray) -> Any:
        """The workspace's :class:`~tmpc.qp.solution.Solution` for the QP at θ."""
        return self._sequence.solve(self.parametric.instantiate(theta))

    def check(self, theta: FloatArray, solution: Any, z_star: FloatArray) -> Checked:
        """Certify the solution for the QP at θ and measure it against ``z_star``."""
        if not solution.optimal or solution.x is None:
            return Checked(False, float("inf"), "", solution.iterations)
        qp = self.parametric.instantiate(theta)
        certificate = certify(qp, solution.x, solution.y, PROFILES["default"], y_eq=solution.y_eq)
        return Checked(
            certificate.optimal, relative_dz(solution.x, z_star), "", solution.iterations
        )


def tinympc_available() -> bool:
    """True when TinyMPC's Python package imports."""
    try:
        import tinympc  # noqa: F401
    except ImportError:
        return False
    return True


class TinyMpcHover:
    """TinyMPC on the Crazyflie hover problem of ``robot`` (see the module docstring).

    ``solve(θ)`` sets the initial state and the hover reference of θ and runs ADMM
    (absolute primal and dual tolerance ``tolerance``, at most ``max_iter``
    iterations), warm-started from the previous solve as TinyMPC does.
    """

    def __init__(
        self, robot: Any, tolerance: float = 1e-3, max_iter: int = 100, rho: float = 5.0
    ) -> None:
        import tinympc

        if robot.name != "crazyflie":
            raise ConfigError(
                f"the TinyMPC baseline is the Crazyflie hover problem, not {robot.name}"
            )
        cfg = robot.config
        mpc = robot.mpc
        self._solver = tinympc.TinyMPC()
        u_h = cfg.hover_command
        self._solver.setup(
            np.asarray(robot.A), np.asarray(robot.B), np.diag(cfg.state_cost),
            np.diag(cfg.input_cost), cfg.horizon + 1, rho=rho,
            x_min=np.full(12, -cfg.state_bound), x_max=np.full(12, cfg.state_bound),
            u_min=np.full(4, -u_h), u_max=np.full(4, 1.0 - u_h),
            abs_pri_tol=tolerance, abs_dua_tol=tolerance, max_iter=max_iter,
        )  # fmt: skip
        self._reference = np.zeros((12, cfg.horizon + 1))
        self._n = mpc.condensed().n
        self.max_iter = max_iter

    def solve(self, theta: FloatArray) -> tuple[FloatArray, int, bool]:
        """``(z, iterations, solved)``: the horizon's inputs ``Δu_0..Δu_{N-1}``."""
        solver = self._solver
        solver.set_x0(theta[:12])
        reference = self._reference
        reference[:3, :] = theta[12:15, None]
        solver.set_x_ref(reference)
        controls = solver.solve()["controls_all"]
        solution = solver._solver.solution
        return np.ravel(controls)[: self._n], int(solution.iter), bool(solution.solved)

    def check(self, theta: FloatArray, answer: Any, z_star: FloatArray) -> Checked:
        """Not certified (ADMM); its distance to the exact optimum."""
        z, iterations, _ = answer
        return Checked(False, relative_dz(np.asarray(z, dtype=float), z_star), "", iterations)
