r"""A small condensed MPC with a known structure, for tests and examples.

A point mass in the plane (two decoupled double integrators, sampling period
``dt``) is steered from ``x_0 = (p, v)`` towards a reference position ``r``
over ``N`` steps:

.. math::

    x_{k+1} = A x_k + B u_k,\quad
    A = \begin{bmatrix} I & dt\,I \\ 0 & I \end{bmatrix},\;
    B = \begin{bmatrix} \tfrac{dt^2}{2} I \\ dt\,I \end{bmatrix},

    \min_{u}\; \sum_{k=1}^{N} w_p \lVert p_k - r\rVert^2 + w_v \lVert v_k\rVert^2
        + \sum_{k=0}^{N-1} ρ \lVert u_k\rVert^2
    \quad\text{s.t.}\quad |u_k| \le u_{max},\; |v_k| \le v_{max}\;(k = 1..N).

Condensing ``X = Φ x_0 + Γ z`` (``z`` the stacked inputs) gives the
:class:`~tmpc.qp.parametric.ParametricQP` with θ = ``(p_0, v_0, r)`` (6 entries, three
tokens ``x0.position``, ``x0.velocity``, ``reference``), ``n = 2N`` and
``m = 8N`` one-sided rows (input and velocity limits, both sides).
:func:`double_integrator_dataset` samples θ, solves with DAQP, certifies each
answer and returns a :class:`~tmpc.datasets.store.Dataset` like ``tmpc data`` writes.
"""

from __future__ import annotations

import numpy as np

from tmpc.datasets.store import Dataset
from tmpc.learn.features import ProblemSpec
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.rows import RowMetadata

__all__ = ["DOUBLE_INTEGRATOR_TOKENS", "double_integrator_dataset", "double_integrator_qp"]

#: Tokens of θ = (p_0, v_0, r).
DOUBLE_INTEGRATOR_TOKENS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("x0.position", (0, 1)),
    ("x0.velocity", (2, 3)),
    ("reference", (4, 5)),
)


def double_integrator_qp(
    horizon: int = 5,
    dt: float = 0.2,
    max_input: float = 1.0,
    max_velocity: float = 1.5,
    weights: tuple[float, float, float] = (1.0, 0.1, 0.05),
) -> ParametricQP:
    """The condensed MPC above; ``weights = (w_p, w_v, ρ)``."""
    N = horizon
    eye = np.eye(2)
    A = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
    B = np.vstack([0.5 * dt**2 * eye, dt * eye])
    Phi = np.zeros((4 * N, 4))
    Gamma = np.zeros((4 * N, 2 * N))
    power = np.eye(4)
    for k in range(N):
        power = A @ power
        Phi[4 * k : 4 * k + 4] = power
        for j in range(k + 1):
            Gamma[4 * k : 4 * k + 4, 2 * j : 2 * j + 2] = np.linalg.matrix_power(A, k - j) @ B
    w_p, w_v, rho = weights
    Qbar = np.kron(np.eye(N), np.diag([w_p, w_p, w_v, w_v]))
    E = np.kron(np.ones((N, 1)), np.vstack([eye, np.zeros((2, 2))]))  # X_ref = E r
    P = 2.0 * (Gamma.T @ Qbar @ Gamma + rho * np.eye(2 * N))
    q_theta = 2.0 * Gamma.T @ Qbar @ np.hstack([Phi, -E])
    G_rows, h0, h_theta, stage, quantity, side = [], [], [], [], [], []
    for k in range(N):
        vel = slice(4 * k + 2, 4 * k + 4)
        for axis in range(2):
            u_row = np.zeros(2 * N)
            u_row[2 * k + axis] = 1.0
            v_row, v_theta = Gamma[vel][axis], np.hstack([Phi[vel][axis], np.zeros(2)])
            for sign in (1.0, -1.0):
                G_rows += [sign * u_row, sign * v_row]
                h0 += [max_input, max_velocity]
                h_theta += [np.zeros(6), -sign * v_theta]
                stage += [k, k + 1]
                quantity += [f"u[{axis}]", f"v[{axis}]"]
                side += [int(sign), int(sign)]
    G = np.array(G_rows)
    m = G.shape[0]
    pair = np.arange(m).reshape(-1, 2, 2)[:, ::-1, :].reshape(-1)  # upper <-> lower
    rows = RowMetadata(np.array(stage), tuple(quantity), np.array(side), pair)
    return ParametricQP(
        P, G, np.zeros(2 * N), q_theta, np.array(h0), np.array(h_theta), rows=rows, name="di"
    )


def double_integrator_dataset(
    n: int, seed: int = 0, horizon: int = 5
) -> tuple[Dataset, ParametricQP, ProblemSpec]:
    """``n`` certified instances of :func:`double_integrator_qp` with θ drawn uniformly.

    Positions and references in ``[-4, 4]`` m, initial velocities in
    ``[-1.2, 1.2]`` m/s (so that every instance is feasible).
    """
    from tmpc.solvers import solve

    pqp = double_integrator_qp(horizon)
    rng = np.random.default_rng(seed)
    theta = np.hstack(
        [rng.uniform(-4, 4, (n, 2)), rng.uniform(-1.2, 1.2, (n, 2)), rng.uniform(-4, 4, (n, 2))]
    )
    columns: dict[str, list] = {name: [] for name in ("active", "strong", "z", "y", "obj")}
    residuals: dict[str, list] = {"primal": [], "dual": [], "gap": []}
    for t in theta:
        solution = solve(pqp.instantiate(t), "daqp")
        cert = solution.certificate
        assert cert is not None and solution.x is not None
        columns["active"].append(cert.active)
        columns["strong"].append(cert.strongly_active)
        columns["z"].append(solution.x)
        columns["y"].append(cert.y)
        columns["obj"].append(cert.objective)
        residuals["primal"].append(cert.primal_residual)
        residuals["dual"].append(cert.dual_residual)
        residuals["gap"].append(cert.duality_gap)
    dataset = Dataset(
        robot="double_integrator",
        robot_config={"horizon": horizon},
        index=np.arange(n, dtype=np.int64),
        theta=theta,
        active=np.array(columns["active"], dtype=bool),
        strongly_active=np.array(columns["strong"], dtype=bool),
        z=np.array(columns["z"]),
        y=np.array(columns["y"]),
        objective=np.array(columns["obj"]),
        solver=np.array(["daqp"] * n),
        primal_residual=np.array(residuals["primal"]),
        dual_residual=np.array(residuals["dual"]),
        duality_gap=np.array(residuals["gap"]),
        meta={"generator": "tmpc.learn.synthetic", "seed": seed},
    )
    spec = ProblemSpec.from_qp("double_integrator", pqp, DOUBLE_INTEGRATOR_TOKENS)
    return dataset, pqp, spec
