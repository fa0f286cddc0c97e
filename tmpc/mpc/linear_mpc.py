r"""Linear MPC problems as parametric QPs, condensed or sparse.

:class:`LinearMPC` holds a linear time-invariant MPC problem (dynamics,
quadratic costs, boxes, polytopic stage constraints, horizon) and turns it into
a :class:`~tmpc.qp.parametric.ParametricQP` whose parameter is
θ = (x0, r_1, ..., r_N): the initial state and the state reference trajectory.
:meth:`LinearMPC.condensed` eliminates the states (inputs only, as qpmpc and
the Upkie balancer do); :meth:`LinearMPC.sparse` keeps them as variables with
the dynamics as equality rows. Both share the same inequality rows, in the same
order, with the same :class:`~tmpc.qp.rows.RowMetadata`, so an active set means the
same thing in both.

A robot maps its own low-dimensional parameter (state, target velocity, hover
position, ...) onto θ with :meth:`tmpc.qp.parametric.ParametricQP.compose`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError, InvalidProblemError
from tmpc.mpc.inputs import check_limits, check_matrix, check_names
from tmpc.mpc.stages import StageRows, box_rows, concat_rows
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.rows import RowMetadata

__all__ = ["LinearMPC"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LinearMPC:
    r"""A linear MPC problem with a reference trajectory as parameter.

    The problem, for the initial state :math:`x_0` and the state reference
    :math:`r_1, \dots, r_N`:

    .. math::

        \min_{u_0..u_{N-1}}\;
        \tfrac12 \sum_{k=1}^{N-1} (x_k - r_k)^\top Q (x_k - r_k)
        + \tfrac12 (x_N - r_N)^\top P (x_N - r_N)
        + \tfrac12 \sum_{k=0}^{N-1} u_k^\top R u_k

    subject to :math:`x_{k+1} = A x_k + B u_k` and

    * state box :math:`\underline x \le x_k \le \overline x` for
      :math:`k = 1..N` (the given :math:`x_0` is not constrained),
    * input box :math:`\underline u \le u_k \le \overline u` for :math:`k = 0..N-1`,
    * polytopic stage rows :math:`C x_k + D u_k \le e` for :math:`k = 0..N-1`;
      at :math:`k = 0` the rows whose :math:`D` row is zero are dropped (they
      constrain only the given :math:`x_0`).

    The stage cost of :math:`x_0` is a constant and is left out.
    θ = (x0, r_1, ..., r_N), of size :math:`(N + 1) n_x`.

    **Condensed** (:meth:`condensed`, decision :math:`U = (u_0..u_{N-1})`). With
    :math:`X = (x_1..x_N) = Φ x_0 + Ψ U`, :math:`Φ = [A; A^2; …; A^N]` and
    :math:`Ψ_{kj} = A^{k-1-j} B` for :math:`j < k` (block rows
    :math:`k = 1..N`), :math:`\bar Q = \mathrm{diag}(Q, …, Q, P)`,
    :math:`\bar R = \mathrm{diag}(R, …, R)`:

    .. math::

        H = Ψ^\top \bar Q Ψ + \bar R,\qquad
        q(θ) = Ψ^\top \bar Q Φ\, x_0 - Ψ^\top \bar Q\, r,

    and a row :math:`s_x^\top x_k + s_u^\top u_k \le e` becomes
    :math:`(s_x^\top Ψ_k + s_u^\top E_k) U \le e - s_x^\top Φ_k x_0` with
    :math:`Φ_0 = I, Ψ_0 = 0`. These maps are matrices computed once.

    **Sparse** (:meth:`sparse`, decision :math:`z = (u_0..u_{N-1}, x_1..x_N)`):
    Hessian :math:`\mathrm{diag}(\bar R, \bar Q)`, :math:`q(θ) = (0, -\bar Q r)`,
    equality rows :math:`x_1 - B u_0 = A x_0` and
    :math:`x_{k+1} - A x_k - B u_k = 0`, and the same inequality rows (the
    state rows act on :math:`x_k` directly; at :math:`k = 0` the term
    :math:`C x_0` moves to :math:`h(θ)`). Both forms put the inputs first, so
    ``z[:nu]`` is :math:`u_0` in both.

    **Rows**, in both forms, stage by stage (``k = 0..N``): the state box of
    :math:`x_k` (``k >= 1``), the input box of :math:`u_k`, then the
    polytopic rows (``k < N``). A two-sided box entry is two rows, upper side
    first (``side`` +1/-1, linked by ``pair``); an infinite side has no row.

    Parameters
    ----------
    A, B:
        ``(nx, nx)`` and ``(nx, nu)`` discrete dynamics.
    Q, R:
        ``(nx, nx)`` PSD stage state cost and ``(nu, nu)`` PD input cost.
    horizon:
        Number of steps ``N >= 1``.
    P:
        ``(nx, nx)`` PSD terminal cost; ``Q`` when omitted.
    state_lower, state_upper, input_lower, input_upper:
        Box limits (``±inf`` entries allowed), or ``None`` for none.
    C, D, e:
        ``(nc, nx)``, ``(nc, nu)``, ``(nc,)`` polytopic stage rows
        ``C x_k + D u_k <= e`` (``None`` for none; ``C`` or ``D`` alone is
        allowed, the other is then zero).
    state_names, input_names, constraint_names:
        Names used in the row metadata; ``x[i]``, ``u[i]``, ``c[i]`` by default.
    name:
        Short name of the problem (messages, QP names).
    """

    A: FloatArray
    B: FloatArray
    Q: FloatArray
    R: FloatArray
    horizon: int
    P: FloatArray | None = None
    state_lower: FloatArray | None = None
    state_upper: FloatArray | None = None
    input_lower: FloatArray | None = None
    input_upper: FloatArray | None = None
    C: FloatArray | None = None
    D: FloatArray | None = None
    e: FloatArray | None = None
    state_names: tuple[str, ...] | None = None
    input_names: tuple[str, ...] | None = None
    constraint_names: tuple[str, ...] | None = None
    name: str = "mpc"
    _stages: tuple[StageRows, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = check_matrix(self.A, "A")
        nx = A.shape[0]
        if A.shape != (nx, nx):
            raise InvalidProblemError(f"A has shape {A.shape}, expected a square (nx, nx) matrix")
        B = check_matrix(self.B, "B", (nx, None))
        nu = B.shape[1]
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int | np.integer):
            raise InvalidProblemError(f"horizon must be an integer, got {self.horizon!r}")
        if self.horizon < 1:
            raise InvalidProblemError(f"horizon must be >= 1, got {self.horizon}")
        values: dict[str, object] = {
            "A": A,
            "B": B,
            "Q": check_matrix(self.Q, "Q", (nx, nx)),
            "R": check_matrix(self.R, "R", (nu, nu)),
            "P": check_matrix(self.Q if self.P is None else self.P, "P", (nx, nx)),
            "horizon": int(self.horizon),
        }
        for key, size in (("state_lower", nx), ("state_upper", nx)):
            values[key] = check_limits(getattr(self, key), key, size)
        for key, size in (("input_lower", nu), ("input_upper", nu)):
            values[key] = check_limits(getattr(self, key), key, size)
        for kind in ("state", "input"):
            lower, upper = values[f"{kind}_lower"], values[f"{kind}_upper"]
            if lower is not None and upper is not None and np.any(lower > upper):  # type: ignore[operator]
                raise InvalidProblemError(
                    f"{kind}_lower exceeds {kind}_upper at entries "
                    f"{np.flatnonzero(lower > upper).tolist()}: the problem is infeasible"  # type: ignore[operator]
                )
        values.update(self._polytope(nx, nu))
        values["state_names"] = check_names(self.state_names, "state_names", "x", nx)
        values["input_names"] = check_names(self.input_names, "input_names", "u", nu)
        nc = 0 if values["e"] is None else len(values["e"])  # type: ignore[arg-type]
        values["constraint_names"] = check_names(self.constraint_names, "constraint_names", "c", nc)
        for key, value in values.items():
            object.__setattr__(self, key, value)
        object.__setattr__(
            self, "_stages", tuple(self._stage_rows(k) for k in range(self.horizon + 1))
        )

    def _polytope(self, nx: int, nu: int) -> dict[str, FloatArray | None]:
        if self.e is None:
            if self.C is not None or self.D is not None:
                raise InvalidProblemError(
                    "C or D given without e: pass the limits e of C x + D u <= e"
                )
            return {"C": None, "D": None, "e": None}
        e = check_matrix(self.e, "e", (None,))
        nc = e.shape[0]
        C = np.zeros((nc, nx)) if self.C is None else check_matrix(self.C, "C", (nc, nx))
        D = np.zeros((nc, nu)) if self.D is None else check_matrix(self.D, "D", (nc, nu))
        return {"C": C, "D": D, "e": e}

    # ------------------------------------------------------------------ sizes
    @property
    def nx(self) -> int:
        """State dimension."""
        return int(self.A.shape[0])

    @property
    def nu(self) -> int:
        """Input dimension."""
        return int(self.B.shape[1])

    @property
    def n_params(self) -> int:
        """Size of θ = (x0, r_1..r_N): ``(N + 1) nx``."""
        return (self.horizon + 1) * self.nx

    @property
    def stages(self) -> tuple[StageRows, ...]:
        """The inequality rows of each stage ``k = 0..N`` (before condensing)."""
        return self._stages

    def parameter_names(self) -> tuple[str, ...]:
        """Names of θ's entries: ``x0[<state>]`` then ``r<k>[<state>]``."""
        names = [f"x0[{s}]" for s in self._names("state")]
        for k in range(1, self.horizon + 1):
            names += [f"r{k}[{s}]" for s in self._names("state")]
        return tuple(names)

    def theta(self, x0: ArrayLike, reference: ArrayLike | None = None) -> FloatArray:
        """θ for ``x0`` and a reference: ``(nx,)`` constant, ``(N, nx)`` per stage, or zero."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.nx,):
            raise InvalidParameterError(f"x0 has shape {x0.shape}, expected ({self.nx},)")
        N = self.horizon
        if reference is None:
            ref = np.zeros((N, self.nx))
        else:
            ref = np.asarray(reference, dtype=float)
            if ref.shape == (self.nx,):
                ref = np.tile(ref, (N, 1))
            elif ref.shape != (N, self.nx):
                raise InvalidParameterError(
                    f"reference has shape {ref.shape}, expected ({self.nx},) or ({N}, {self.nx})"
                )
        return np.concatenate([x0, ref.ravel()])

    # ---------------------------------------------------------- construction
    def _names(self, kind: str) -> tuple[str, ...]:
        names = getattr(self, f"{kind}_names")
        assert names is not None  # filled by __post_init__
        return tuple(names)

    def _stage_rows(self, k: int) -> StageRows:
        nx, nu, N = self.nx, self.nu, self.horizon
        parts = []
        if k >= 1:
            names = self._names("state")
            parts.append(box_rows(k, self.state_lower, self.state_upper, names, True, nx, nu))
        if k < N:
            names = self._names("input")
            parts.append(box_rows(k, self.input_lower, self.input_upper, names, False, nx, nu))
        if k < N and self.e is not None:
            assert self.C is not None and self.D is not None
            keep = np.any(self.D != 0, axis=1) if k == 0 else np.ones(len(self.e), dtype=bool)
            names = tuple(
                n for n, kept in zip(self._names("constraint"), keep, strict=True) if kept
            )
            no_pair = np.full(len(names), -1, dtype=np.int64)
            parts.append(
                StageRows(k, self.C[keep], self.D[keep], self.e[keep], names, 0 * no_pair, no_pair)
            )
        return concat_rows(k, parts, nx, nu)

    def rows(self) -> RowMetadata:
        """Metadata of the inequality rows (the same for both forms)."""
        every = concat_rows(-1, list(self._stages), self.nx, self.nu)
        stage = np.concatenate([np.full(len(b.e), b.stage) for b in self._stages])
        return RowMetadata(stage, every.quantity, every.side, every.pair)

    def prediction_matrices(self) -> tuple[FloatArray, FloatArray]:
        """``(Φ, Ψ)`` with ``(x_1..x_N) = Φ x0 + Ψ U``: shapes ``(N nx, nx)``, ``(N nx, N nu)``."""
        nx, nu, N = self.nx, self.nu, self.horizon
        Phi = np.zeros((N * nx, nx))
        Psi = np.zeros((N * nx, N * nu))
        power = np.eye(nx)
        for k in range(N):  # block row k holds x_{k+1}
            rows = slice(k * nx, (k + 1) * nx)
            if k > 0:
                Psi[rows, : k * nu] = self.A @ Psi[(k - 1) * nx : k * nx, : k * nu]
            Psi[rows, k * nu : (k + 1) * nu] = self.B
            power = self.A @ power
            Phi[rows] = power
        return Phi, Psi

    def _cost_blocks(self) -> tuple[FloatArray, FloatArray]:
        N = self.horizon
        Qbar = np.asarray(np.kron(np.eye(N), self.Q), dtype=np.float64)
        Qbar[-self.nx :, -self.nx :] = self.P
        return Qbar, np.asarray(np.kron(np.eye(N), self.R), dtype=np.float64)

    def _inequalities(self, sparse: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(G, h0, h_theta)`` of the stage rows in the condensed or sparse variables."""
        nx, nu, N = self.nx, self.nu, self.horizon
        nU = N * nu
        n = nU + (N * nx if sparse else 0)
        Phi, Psi = self.prediction_matrices()
        G, h_theta = [], []
        for block in self._stages:
            k, r = block.stage, len(block.e)
            Gk, hk = np.zeros((r, n)), np.zeros((r, self.n_params))
            if k == 0:  # x0 is the parameter: its rows move to h(θ)
                hk[:, :nx] = -block.Sx
            elif sparse:
                Gk[:, nU + (k - 1) * nx : nU + k * nx] = block.Sx
            else:
                Gk += block.Sx @ Psi[(k - 1) * nx : k * nx]
                hk[:, :nx] = -block.Sx @ Phi[(k - 1) * nx : k * nx]
            if k < N:
                Gk[:, k * nu : (k + 1) * nu] += block.Su
            G.append(Gk)
            h_theta.append(hk)
        return np.vstack(G), np.concatenate([b.e for b in self._stages]), np.vstack(h_theta)

    def condensed(self) -> ParametricQP:
        """The condensed QP in ``U = (u_0..u_{N-1})`` (see the class docstring)."""
        Phi, Psi = self.prediction_matrices()
        Qbar, Rbar = self._cost_blocks()
        PsiQ = Psi.T @ Qbar
        H = PsiQ @ Psi + Rbar
        G, h0, h_theta = self._inequalities(sparse=False)
        return ParametricQP(
            P=0.5 * (H + H.T),
            G=G,
            q0=np.zeros(H.shape[0]),
            q_theta=np.hstack([PsiQ @ Phi, -PsiQ]),
            h0=h0,
            h_theta=h_theta,
            rows=self.rows(),
            name=f"{self.name} (condensed)",
        )

    def sparse(self) -> ParametricQP:
        """The sparse QP in ``z = (u_0..u_{N-1}, x_1..x_N)`` (see the class docstring)."""
        nx, nu, N = self.nx, self.nu, self.horizon
        nU, n = N * nu, N * (nu + nx)
        Qbar, Rbar = self._cost_blocks()
        H = np.zeros((n, n))
        H[:nU, :nU] = Rbar
        H[nU:, nU:] = Qbar
        q_theta = np.zeros((n, self.n_params))
        q_theta[nU:, nx:] = -Qbar
        Aeq = np.zeros((N * nx, n))
        Aeq[:, :nU] = np.kron(np.eye(N), -self.B)
        Aeq[:, nU:] = np.eye(N * nx) - np.kron(np.eye(N, k=-1), self.A)
        b_theta = np.zeros((N * nx, self.n_params))
        b_theta[:nx, :nx] = self.A
        G, h0, h_theta = self._inequalities(sparse=True)
        return ParametricQP(
            P=H,
            G=G,
            q0=np.zeros(n),
            q_theta=q_theta,
            h0=h0,
            h_theta=h_theta,
            A=Aeq,
            b0=np.zeros(N * nx),
            b_theta=b_theta,
            rows=self.rows(),
            name=f"{self.name} (sparse)",
        )

    def inputs(self, z: ArrayLike) -> FloatArray:
        """The ``(N, nu)`` input sequence held in a decision vector of either form."""
        z = np.asarray(z, dtype=float)
        return z[: self.horizon * self.nu].reshape(self.horizon, self.nu)

    def predict(self, x0: ArrayLike, inputs: ArrayLike) -> FloatArray:
        """The ``(N + 1, nx)`` states ``x_0..x_N`` under ``inputs`` (``(N, nu)`` or flat)."""
        x = np.asarray(x0, dtype=float)
        U = np.asarray(inputs, dtype=float).reshape(self.horizon, self.nu)
        states = [x]
        for u in U:
            x = self.A @ x + self.B @ u
            states.append(x)
        return np.array(states)
