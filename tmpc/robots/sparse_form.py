r"""The sparse form of a robot's QP: the paper's ``A y = b, C y ≤ d``, states kept as variables.

tmpc's robots solve the condensed QP (the inputs only). The paper writes its QP
with ``y`` stacking inputs and states and the dynamics as equality rows.
:func:`sparse_form` builds that form of a robot's QP for the same θ:

* decision ``z = (U, X)``, where ``U`` is the condensed decision itself and
  ``X = (x_1..x_N)`` the predicted states (:meth:`SparseForm.lift` maps a
  condensed ``U`` to its ``z``);
* the same inequality rows in the same order, with the same stage, quantity,
  side and pair, so an active set means the same rows in both forms.

Every form is checked before it is returned: eliminating ``X`` through the
equalities (:func:`condense`) must give back the robot's own QP — the same
``P``, ``q(θ)``, ``G`` and ``h(θ)`` to 1e-8 relative — so both have the same
optimum ``U`` and the same active set for every θ; only the objective differs,
by a term that depends on θ alone. Sources:

* **a robot built on a** :class:`~tmpc.mpc.linear_mpc.LinearMPC` (``robot.mpc``:
  Upkie, Crazyflie, :class:`~tmpc.robots.linear.LinearRobot`):
  ``mpc.sparse()`` composed with the robot's map θ → (x_0, r_1..r_N), where
  x_0 = θ[``initial_state``] and the reference part is the least-squares map
  that makes ``mpc.condensed()`` equal ``robot.qp`` (the check above proves it
  does; references the condensed QP cannot tell apart give the same optimum).
* **Atlas** (:class:`~tmpc.robots.atlas.Atlas`, a condensed ReLU-QP export):
  built from tmpc's own linearisation ``(A_d, B_d)`` of the URDF model
  (:mod:`tmpc.robots.atlas_dynamics`) and ReLU-QP's cost (``atlas/PROVENANCE.md``):
  ``Q`` and ``R = 1e-3 I`` below, terminal cost and gain ``K`` the LQR of
  ``(A_d, B_d, Q, R)``. Decision ``(δu_0, δu_1, x_1, x_2)`` with
  ``u_k = -K x_k + δu_k``; objective
  ``½ (x_1ᵀ Q x_1 + x_2ᵀ P x_2 + u_0ᵀ R u_0 + u_1ᵀ R u_1)``; equalities
  ``x_1 - B δu_0 = (A - B K) x_0`` and ``x_2 - (A - B K) x_1 - B δu_1 = 0``;
  rows ``|u_ref + u_k| ≤ τ_max`` (stage 0 on ``δu_0`` with ``K x_0`` in
  ``h(θ)``, stage 1 on ``δu_1 - K x_1``), interleaved upper/lower as in
  :func:`tmpc.robots.atlas.export_qp`.
* **any other robot**: :class:`~tmpc.errors.InvalidProblemError` saying why.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidProblemError
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.mpc.lqr import lqr
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.rows import RowMetadata
from tmpc.robots.base import Robot

__all__ = ["ATLAS_INPUT_COST", "ATLAS_STATE_COST", "SparseForm", "condense", "sparse_form"]

FloatArray = NDArray[np.float64]

#: ReLU-QP's Atlas state cost diagonal (``atlas/PROVENANCE.md``): joint angles, then velocities.
ATLAS_STATE_COST: tuple[float, ...] = (
    *(1e3,) * 12, *(1e1, 1e1, 1e3) * 3, *(1e1,) * 8,
    *(1e2,) * 12, *(1.0, 1.0, 1e2) * 3, *(1.0,) * 8,
)  # fmt: skip
#: ReLU-QP's Atlas input cost ``R = ATLAS_INPUT_COST · I``.
ATLAS_INPUT_COST = 1e-3
#: Largest relative difference between the condensed sparse form and the robot's QP.
TOLERANCE = 1e-8


@dataclass(frozen=True, eq=False)
class SparseForm:
    """A robot's QP in the sparse form (module docstring).

    Attributes
    ----------
    qp:
        The sparse :class:`ParametricQP` in ``z = (U, X)``, with the robot's θ and rows.
    n_condensed:
        Length of ``U``, the robot's own decision (``robot.qp.n``).
    """

    qp: ParametricQP
    n_condensed: int

    def __post_init__(self) -> None:
        qp, n = self.qp, self.n_condensed
        if qp.A is None or qp.A.shape[0] != qp.n - n:
            raise InvalidProblemError(
                f"{qp.name}: a sparse form needs one equality row per state variable "
                f"({qp.n - n}), got {None if qp.A is None else qp.A.shape[0]}"
            )

    @cached_property
    def _states(self) -> tuple[Any, FloatArray, FloatArray, FloatArray]:
        """LU factor of the equalities' state block, their input block, and ``b``'s map."""
        assert self.qp.A is not None and self.qp.b0 is not None and self.qp.b_theta is not None
        n = self.n_condensed
        factor = scipy.linalg.lu_factor(self.qp.A[:, n:])
        return factor, self.qp.A[:, :n], self.qp.b0, self.qp.b_theta

    def lift(self, u: ArrayLike, theta: ArrayLike) -> FloatArray:
        """``z = (U, X)`` for condensed decisions ``U`` at θ (``(n,)`` and ``(d,)``, or batches)."""
        factor, A_u, b0, b_theta = self._states
        U = np.atleast_2d(np.asarray(u, dtype=float))
        theta_2d = np.atleast_2d(np.asarray(theta, dtype=float))
        rhs = b0 + theta_2d @ b_theta.T - U @ A_u.T
        X = scipy.linalg.lu_solve(factor, rhs.T).T
        z = np.hstack([U, X])
        return z[0] if np.ndim(u) == 1 else z


def condense(form: SparseForm) -> dict[str, FloatArray]:
    """The condensed QP of ``form``: ``X`` eliminated through the equalities.

    With ``z = T U + t(θ)``, ``T = [I; -A_X⁻¹ A_U]`` and ``t(θ) = [0; A_X⁻¹ b(θ)]``:
    ``P = Tᵀ P_s T``, ``q(θ) = Tᵀ (P_s t(θ) + q_s(θ))``, ``G = G_s T``,
    ``h(θ) = h_s(θ) - G_s t(θ)``; returned as the fields of a :class:`ParametricQP`.
    """
    factor, A_u, b0, b_theta = form._states
    qp, n = form.qp, form.n_condensed
    T = np.vstack([np.eye(n), -scipy.linalg.lu_solve(factor, A_u)])
    t0 = np.concatenate([np.zeros(n), scipy.linalg.lu_solve(factor, b0)])
    t_theta = np.vstack([np.zeros((n, qp.n_params)), scipy.linalg.lu_solve(factor, b_theta)])
    return {
        "P": T.T @ qp.P @ T,
        "q0": T.T @ (qp.P @ t0 + qp.q0),
        "q_theta": T.T @ (qp.P @ t_theta + qp.q_theta),
        "G": qp.G @ T,
        "h0": qp.h0 - qp.G @ t0,
        "h_theta": qp.h_theta - qp.G @ t_theta,
    }


def sparse_form(robot: Robot) -> SparseForm:
    """The checked sparse form of ``robot.qp`` (module docstring), or InvalidProblemError."""
    from tmpc.robots.atlas import Atlas

    if isinstance(robot, Atlas):
        form = _atlas_form(robot)
    elif isinstance(getattr(robot, "mpc", None), LinearMPC):
        form = _linear_mpc_form(robot, robot.mpc)  # type: ignore[attr-defined]
    else:
        raise InvalidProblemError(
            f"{robot.name}: its QP is built neither from a LinearMPC (robot.mpc) nor from "
            "Atlas's dynamics, so tmpc knows no states and dynamics to write it in sparse form"
        )
    _check_same_problem(form, robot.qp)
    return form


def _check_same_problem(form: SparseForm, qp: ParametricQP) -> None:
    """InvalidProblemError unless condensing ``form`` gives ``qp`` and its rows are ``qp``'s."""
    mine, theirs = form.qp.rows, qp.rows
    same_rows = (form.qp.m, form.qp.n_params, mine.quantity) == (qp.m, qp.n_params, theirs.quantity)
    same_rows = same_rows and all(
        np.array_equal(getattr(mine, key), getattr(theirs, key))
        for key in ("stage", "side", "pair")
    )
    if not same_rows:
        raise InvalidProblemError(
            f"{qp.name}: the sparse form's rows or θ differ from the robot's QP "
            f"({form.qp.m} rows, θ of size {form.qp.n_params}, against {qp.m} and {qp.n_params})"
        )
    for name, value in condense(form).items():
        reference = getattr(qp, name)
        error = float(np.max(np.abs(value - reference), initial=0.0))
        scale = max(1.0, float(np.max(np.abs(reference), initial=0.0)))
        if not error <= TOLERANCE * scale:
            raise InvalidProblemError(
                f"{qp.name}: condensing the sparse form gives another QP ({name} differs by "
                f"{error:.3g}, relative {error / scale:.3g} > {TOLERANCE:g}); its states or "
                "dynamics are not those the robot's QP was condensed from"
            )


def _linear_mpc_form(robot: Robot, mpc: LinearMPC) -> SparseForm:
    """``mpc.sparse()`` composed with the robot's θ map (x_0 given, the reference fitted)."""
    nx, d = mpc.nx, robot.qp.n_params
    initial = np.arange(d)[robot.layout.groups["initial_state"]]
    if initial.size != nx:
        raise InvalidProblemError(
            f"{robot.name}: θ's initial_state has {initial.size} entries, its MPC's state {nx}"
        )
    M = np.zeros((mpc.n_params, d))
    M[np.arange(nx), initial] = 1.0
    condensed = mpc.condensed()
    # q(θ) = Q_x0 x0 + Q_r r: the reference rows of M solve Q_r M_r = Q_robot - Q_x0 M_x0
    Q_x0, Q_r = condensed.q_theta[:, :nx], condensed.q_theta[:, nx:]
    target = robot.qp.q_theta - Q_x0 @ M[:nx]
    M[nx:] = np.linalg.lstsq(Q_r, target, rcond=None)[0]
    return SparseForm(mpc.sparse().compose(M), condensed.n)


def _atlas_form(robot: Any) -> SparseForm:
    """Atlas's sparse form from tmpc's linearisation (module docstring)."""
    from tmpc.robots.atlas import HORIZON, N_JOINTS

    A, B = robot.A, robot.B
    nu, nx = N_JOINTS, 2 * N_JOINTS
    assert HORIZON == 2, "the Atlas sparse form is written for ReLU-QP's horizon 2"
    Q, R = np.diag(ATLAS_STATE_COST), ATLAS_INPUT_COST * np.eye(nu)
    P, K = lqr(A, B, Q, R)
    closed = A - B @ K
    u0, u1, x1, x2 = (slice(i, j) for i, j in ((0, nu), (nu, 2 * nu), (2 * nu, 2 * nu + nx),
                                               (2 * nu + nx, 2 * nu + 2 * nx)))  # fmt: skip
    n = 2 * (nu + nx)
    H = np.zeros((n, n))
    H[u0, u0] = H[u1, u1] = R
    H[x1, x1] = Q + K.T @ R @ K
    H[u1, x1], H[x1, u1] = -R @ K, -K.T @ R
    H[x2, x2] = P
    q_theta = np.zeros((n, nx))
    q_theta[u0] = -R @ K
    A_eq = np.zeros((2 * nx, n))
    A_eq[:nx, x1], A_eq[:nx, u0] = np.eye(nx), -B
    A_eq[nx:, x2], A_eq[nx:, x1], A_eq[nx:, u1] = np.eye(nx), -closed, -B
    b_theta = np.vstack([closed, np.zeros((nx, nx))])
    upper = np.zeros((2 * nu, n))  # u_k + u_ref within ±τ_max, per stage and joint
    upper[:nu, u0], upper[nu:, u1], upper[nu:, x1] = np.eye(nu), np.eye(nu), -K
    limits = np.tile(robot.torque_limits, 2)
    reference = np.tile(robot.export.u_ref, 2)
    upper_theta = np.vstack([K, np.zeros((nu, nx))])
    rows = robot.qp.rows
    qp = ParametricQP(
        P=0.5 * (H + H.T),
        G=_interleave(upper, -upper),
        q0=np.zeros(n),
        q_theta=q_theta,
        h0=_interleave(limits - reference, limits + reference),
        h_theta=_interleave(upper_theta, -upper_theta),
        A=A_eq,
        b0=np.zeros(2 * nx),
        b_theta=b_theta,
        rows=RowMetadata(rows.stage, rows.quantity, rows.side, rows.pair),  # structure of this G
        name="atlas (sparse)",
    )
    return SparseForm(qp, 2 * nu)


def _interleave(upper: FloatArray, lower: FloatArray) -> FloatArray:
    """Rows ``upper[i]`` at ``2i`` and ``lower[i]`` at ``2i + 1`` (the export's row order)."""
    out = np.empty((2 * upper.shape[0], *upper.shape[1:]))
    out[0::2], out[1::2] = upper, lower
    return out
