"""The three robots: reference models reproduced, equilibria, closed loops, errors."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import tmpc.robots
from tmpc.config import reference_file
from tmpc.errors import ConfigError, DataNotFoundError, InvalidParameterError
from tmpc.mpc.lqr import lqr
from tmpc.qp.certificate import certify
from tmpc.qp.program import QP
from tmpc.robots import ROBOTS, Robot, load
from tmpc.robots.atlas import JOINTS
from tmpc.robots.atlas_dynamics import build_tree
from tmpc.robots.upkie import whlipbal_config
from tmpc.solvers.daqp_ import DaqpAdapter


def solve(qp: QP) -> tuple[np.ndarray, np.ndarray]:
    """Certified DAQP solution and active mask."""
    adapter = DaqpAdapter()
    solution = adapter.solve(qp, None, dict(adapter.default_settings))
    assert solution.status == "optimal" and solution.x is not None
    certificate = certify(qp, solution.x, solution.y)
    assert certificate.optimal, certificate.failures()
    return solution.x, certificate.active


def controller(robot: Robot):  # type: ignore[no-untyped-def]
    return lambda theta: solve(robot.qp.instantiate(theta))[0]


def data_or_skip(*parts: str) -> Path:
    try:
        return reference_file(*parts)
    except DataNotFoundError as error:
        pytest.skip(str(error))


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    data_or_skip("atlas", "atlas_dynamics.npz")
    return {name: load(name) for name in ROBOTS}


# ------------------------------------------------------------------ Crazyflie
def tinympc_matrices(hz: int) -> tuple[np.ndarray, np.ndarray]:
    text = data_or_skip("crazyflie", "tinympc_hover_AB.txt").read_text()
    section = re.search(rf"^## {hz} Hz.*?(?=^## |\Z)", text, flags=re.M | re.S)
    assert section is not None, f"no {hz} Hz section in the reference file"
    lines = section.group(0).splitlines()

    def block(label: str, rows: int) -> np.ndarray:
        start = lines.index(f"{label} =") + 1
        return np.array([[float(v) for v in line.split()] for line in lines[start : start + rows]])

    return block("A", 12), block("B", 12)


@pytest.mark.parametrize("hz", [20, 50, 100])
def test_crazyflie_reproduces_tinympc(hz: int) -> None:
    A_ref, B_ref = tinympc_matrices(hz)
    robot = load("crazyflie", control_rate_hz=float(hz))
    assert robot.A.shape == (12, 12) and robot.B.shape == (12, 4)  # type: ignore[attr-defined]
    np.testing.assert_allclose(robot.A, A_ref, rtol=0, atol=1e-6)  # type: ignore[attr-defined]
    np.testing.assert_allclose(robot.B, B_ref, rtol=0, atol=1e-6)  # type: ignore[attr-defined]


def test_crazyflie_rows_and_limits(robots: dict[str, Robot]) -> None:
    robot = robots["crazyflie"]
    qp, u_hover = robot.qp, robot.config.hover_command
    assert (qp.n, qp.m, qp.n_params) == (40, 320, 15)
    first = [robot.qp.rows.label(i) for i in range(2)]
    assert first == ["motor[0] upper @k=0", "motor[0] lower @k=0"]
    np.testing.assert_allclose(qp.h0[:2], [1 - u_hover, u_hover])
    assert "x upper @k=1" in {qp.rows.label(i) for i in range(qp.m)}


# ---------------------------------------------------------------------- Upkie
@pytest.mark.parametrize("index", [0, 7])
def test_upkie_reproduces_whlipbal(index: int) -> None:
    path = data_or_skip("mpc_qpbenchmark", f"WHLIPBAL{index}.npz")
    with np.load(path, allow_pickle=True) as archive:
        P, q, G, h = (np.asarray(archive[k], dtype=float) for k in ("P", "q", "G", "h"))
    robot = load("upkie", config=whlipbal_config())
    qp = robot.qp
    np.testing.assert_allclose(qp.P, P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qp.G, G, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qp.h0, h, rtol=0, atol=1e-9)
    assert not np.any(qp.h_theta) and not np.any(qp.q0)
    theta, *_ = np.linalg.lstsq(qp.q_theta, q, rcond=None)
    assert np.max(np.abs(qp.q_theta @ theta - q)) < 1e-9 * max(1.0, np.max(np.abs(q)))
    if index == 0:  # the generator starts at x0 = 0 with target velocity 0.5 + cos(0)
        np.testing.assert_allclose(qp.q_theta @ [0, 0, 0, 0, 1.5], q, rtol=0, atol=1e-9)


def test_upkie_balancer_defaults(robots: dict[str, Robot]) -> None:
    cfg = robots["upkie"].config
    assert (cfg.length, cfg.max_ground_accel, cfg.horizon, cfg.sampling_period) == (
        0.58, 10.0, 50, 0.02,
    )  # fmt: skip
    weights = cfg.terminal_cost_weight, cfg.stage_state_cost_weight, cfg.stage_input_cost_weight
    assert weights == (1.0, 1e-3, 1e-3)
    assert robots["upkie"].qp.rows.label(1) == "ground_accel lower @k=0"


# ---------------------------------------------------------------------- Atlas
def test_atlas_qp_equals_export(robots: dict[str, Robot]) -> None:
    robot = robots["atlas"]
    with np.load(data_or_skip("atlas", "atlas_dynamics.npz")) as archive:
        ex = {k: np.asarray(archive[k], dtype=float) for k in archive.files}
    dx = np.random.default_rng(3).normal(size=58) * 0.1
    qp = robot.qp.instantiate(dx)
    np.testing.assert_allclose(qp.P, ex["H"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(qp.q, ex["g"] + ex["g_x0"] @ dx, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(qp.G[0::2], ex["A"])
    np.testing.assert_array_equal(qp.G[1::2], -ex["A"])
    np.testing.assert_allclose(qp.h[0::2], ex["u"] + ex["lu_x0"] @ dx, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(qp.h[1::2], -ex["l"] - ex["lu_x0"] @ dx, rtol=1e-12, atol=1e-9)
    assert qp.rows.label(8) == "tau[l_leg_hpx] upper @k=0"
    assert qp.rows.label(2 * 29 + 1) == "tau[l_leg_akx] lower @k=1"


def test_atlas_rigid_body_model_reproduces_export(robots: dict[str, Robot]) -> None:
    """Gravity torques = u_ref, and LQR on our (A_d, B_d) gives the export's K and K B_d."""
    robot = robots["atlas"]
    ex = robot.export  # type: ignore[attr-defined]
    q_ref, v_ref = ex.x_ref[:29], ex.x_ref[29:]
    np.testing.assert_allclose(robot.model.bias(q_ref, v_ref), ex.u_ref, atol=1e-9)  # type: ignore[attr-defined]
    # ReLU-QP's cost (atlas/PROVENANCE.md); the joint order is the export's
    Q = np.diag(
        np.r_[1e3 * np.ones(12), np.tile([1e1, 1e1, 1e3], 3), 1e1 * np.ones(8),
              1e2 * np.ones(12), np.tile([1.0, 1.0, 1e2], 3), np.ones(8)]
    )  # fmt: skip
    _, K = lqr(robot.A, robot.B, Q, 1e-3 * np.eye(29))  # type: ignore[attr-defined]
    np.testing.assert_allclose(K, ex.gain, rtol=0, atol=1e-8 * np.abs(ex.gain).max())
    KB = -ex.A[29:, :29]
    np.testing.assert_allclose(K @ robot.B, KB, rtol=0, atol=1e-8 * np.abs(KB).max())  # type: ignore[attr-defined]


def test_atlas_joint_order_is_the_urdf_breadth_first_order(robots: dict[str, Robot]) -> None:
    """The export's joint order is the breadth-first order from the left foot (URDF efforts)."""
    urdf = data_or_skip("atlas", "atlas_all.urdf")
    bodies = build_tree(urdf, "l_foot")
    assert tuple(b.joint for b in bodies) == JOINTS
    assert [b.parent for b in bodies[:8]] == [-1, 0, 1, 2, 3, 4, 5, 5]
    effort = {
        joint.get("name"): float(joint.find("limit").get("effort"))  # type: ignore[union-attr]
        for joint in ET.parse(urdf).getroot().findall("joint")
    }
    limits = robots["atlas"].torque_limits  # type: ignore[attr-defined]
    np.testing.assert_array_equal(limits, [effort[j] for j in JOINTS])


# ----------------------------------------------------------- every robot
@pytest.mark.parametrize("name", ROBOTS)
def test_equilibrium_stays_put(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    state = robot.equilibrium  # type: ignore[attr-defined]
    theta = robot.theta(state)
    z, active = solve(robot.qp.instantiate(theta))
    np.testing.assert_allclose(z, 0.0, atol=1e-8)  # the MPC asks for the equilibrium input
    assert not active.any()
    u = robot.first_input(z, theta)
    after = state
    for _ in range(5):
        after = robot.step(after, u)
    np.testing.assert_allclose(after, state, atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_simulator_agrees_with_linear_model(robots: dict[str, Robot], name: str) -> None:
    """One nonlinear step from a small perturbation matches A δx + B δu to second order."""
    robot = robots[name]
    nx, nu = robot.nx, robot.nu  # type: ignore[attr-defined]
    equilibrium = robot.equilibrium  # type: ignore[attr-defined]
    theta_eq = robot.theta(equilibrium)
    u_eq = robot.first_input(np.zeros(robot.qp.n), theta_eq)
    rng = np.random.default_rng(7)
    dx, du = 1e-4 * rng.normal(size=nx), 1e-4 * rng.normal(size=nu)
    start = equilibrium.copy()
    if name == "crazyflie":  # 12 reduced states → 13-state simulator state
        start = robot.equilibrium + np.r_[dx[:3], 0.0, dx[3:]]  # type: ignore[attr-defined]
        start[3:7] /= np.linalg.norm(start[3:7])
        dx = robot.theta(start)[:nx] - theta_eq[:nx]
    else:
        start = start + dx
    after = robot.theta(robot.step(start, u_eq + du))[:nx] - theta_eq[:nx]
    predicted = robot.A @ dx + robot.B @ du  # type: ignore[attr-defined]
    assert np.abs(after - predicted).max() < 1e-3 * np.abs(predicted).max()


#: robot: (perturbation of the equilibrium, steps, entries that must return, error ratio).
#: Upkie's reference moves with the robot (r_k = r_0 + k T v): it stops wherever it is. Atlas's
#: arms ring down slowly under ReLU-QP's weights (a 0.5 rad/s hip-roll kick, 2 s).
CLOSED_LOOP = {
    "upkie": (np.array([0.0, 0.05, 0.0, 0.3]), 150, slice(1, 4), 1e-3),
    "crazyflie": (np.r_[0.2, -0.1, 0.1, np.zeros(10)], 80, slice(0, 13), 1e-3),
    "atlas": (np.r_[np.zeros(33), 0.5, np.zeros(24)], 200, slice(0, 58), 0.1),
}


@pytest.mark.parametrize("name", ROBOTS)
def test_closed_loop_converges(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    offset, steps, entries, ratio = CLOSED_LOOP[name]
    equilibrium = robot.equilibrium  # type: ignore[attr-defined]
    run = robot.simulate(equilibrium + offset, controller(robot), steps)
    assert run.states.shape[0] == steps + 1 and run.thetas.shape == (steps, robot.n_params)
    error = np.abs(run.states - equilibrium)[:, entries].max(axis=1)
    assert error[-1] < ratio * error[0], error[:: steps // 10]


@pytest.mark.parametrize("name", ROBOTS)
def test_layout_and_sizes(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    layout = robot.layout
    assert layout.size == robot.n_params == robot.qp.n_params
    assert robot.qp.n == robot.horizon * robot.nu  # type: ignore[attr-defined]
    initial = layout.groups["initial_state"]
    assert initial.stop - initial.start == robot.nx  # type: ignore[attr-defined]
    assert robot.A.shape == (robot.nx, robot.nx)  # type: ignore[attr-defined]
    assert robot.B.shape == (robot.nx, robot.nu)  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ROBOTS)
def test_samplers_are_seeded_and_informative(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    theta = robot.sample(60, seed=5)
    assert theta.shape == (60, robot.n_params)
    np.testing.assert_array_equal(theta, robot.sample(60, seed=5))
    assert not np.array_equal(theta, robot.sample(60, seed=6))
    masks = np.array([solve(robot.qp.instantiate(t))[1] for t in theta])
    assert masks.any(axis=1).mean() >= 0.5  # most instances have an active constraint
    assert len({m.tobytes() for m in masks}) >= 5
    assert robot.initial_states(3, seed=1).shape[0] == 3


def test_closed_loop_sampler(robots: dict[str, Robot]) -> None:
    robot = robots["upkie"]
    theta = robot.sample_closed_loop(12, seed=0, controller=controller(robot), episode_steps=5)
    assert theta.shape == (12, 5)
    np.testing.assert_array_equal(theta[0, :4], robot.initial_states(3, seed=0)[0])


# ---------------------------------------------------------------- errors
def test_bad_inputs_raise(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown robot 'walker'"):
        load("walker")
    with pytest.raises(ConfigError, match="unknown override"):
        load("upkie", horizn=10)
    with pytest.raises(ConfigError, match="must be an integer"):
        load("upkie", horizon="ten")
    with pytest.raises(ConfigError, match="horizon must be >= 1"):
        load("crazyflie", horizon=0)
    with pytest.raises(ConfigError, match="must be > 0"):
        load("upkie", sampling_period=-0.1)
    with pytest.raises(DataNotFoundError, match=r"atlas_dynamics\.npz|directory"):
        load("atlas", data_dir=str(tmp_path / "nowhere"))
    with pytest.raises(DataNotFoundError, match=r"atlas_dynamics\.npz"):
        load("atlas", data_dir=str(tmp_path))
    robot = load("upkie")
    for n in (0, -3):
        with pytest.raises(InvalidParameterError, match="positive"):
            robot.sample(n, seed=0)
    with pytest.raises(InvalidParameterError, match="shape"):
        robot.theta(np.zeros(3))
    with pytest.raises(InvalidParameterError, match="target ground velocity"):
        robot.theta(np.zeros(4), np.zeros(2))
    np.testing.assert_array_equal(robot.theta(np.ones(4), 0.5), [1, 1, 1, 1, 0.5])
    assert tmpc.robots.config_class("upkie").__name__ == "UpkieConfig"
