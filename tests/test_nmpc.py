"""Obstacle NMPC: problem, verification, learned removal with repair, log-sum-exp merge."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")
torch = pytest.importorskip("torch")

from tmpc.config import from_dict, load_yaml  # noqa: E402
from tmpc.errors import CheckpointError, ConfigError, InvalidParameterError  # noqa: E402
from tmpc.nmpc.dataset import DatasetConfig, generate_dataset, load_dataset, save_dataset  # noqa: E402
from tmpc.nmpc.experiment import BenchConfig  # noqa: E402
from tmpc.nmpc.model import ModelConfig, TransformerPredictor, load_model, train_model  # noqa: E402
from tmpc.nmpc.obstacles.lse import LSEEvaluator, lse, lse_gap_bound  # noqa: E402
from tmpc.nmpc.pipeline import PipelineConfig, ReachPredictor, RemovalNMPC  # noqa: E402
from tmpc.nmpc.problem import NMPCConfig, NMPCProblem, Scene  # noqa: E402
from tmpc.nmpc.sampling import ScenarioConfig, sample_scene  # noqa: E402
from tmpc.nmpc.solve import NMPCSolver  # noqa: E402
from tmpc.nmpc.verify import certify_nmpc, violated_obstacles  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def problem() -> NMPCProblem:
    return NMPCProblem(NMPCConfig(horizon=10, sampling_period=0.15))


@pytest.fixture(scope="module")
def solver(problem: NMPCProblem) -> NMPCSolver:
    return NMPCSolver(problem)


def blocked_scene(extra: int = 4) -> Scene:
    """Goal straight ahead behind a disc on the path (surely active), far discs around."""
    far = np.array([[20.0 + 3 * i, -15.0 + 2 * i] for i in range(extra)]).reshape(-1, 2)
    centres = np.vstack([[[1.6, 0.05]], far])
    radii = np.concatenate([[0.5], np.full(extra, 0.4)])
    return Scene(np.array([0.0, 0.0, 0.0, 1.0]), np.array([3.5, 0.0]), centres, radii)


# -- problem and validation ------------------------------------------------------------------


def test_nan_centre_and_radius_rejected() -> None:
    with pytest.raises(InvalidParameterError, match="NaN"):
        Scene(np.zeros(4), np.ones(2), np.array([[np.nan, 1.0]]), np.array([0.3]))
    with pytest.raises(InvalidParameterError, match="radii"):
        Scene(np.zeros(4), np.ones(2), np.array([[1.0, 1.0]]), np.array([np.nan]))
    with pytest.raises(InvalidParameterError, match="negative radius"):
        Scene(np.zeros(4), np.ones(2), np.array([[1.0, 1.0]]), np.array([-0.1]))
    with pytest.raises(InvalidParameterError, match="6 \\+ 3K"):
        Scene.from_theta(np.zeros(8))


def test_start_inside_obstacle_rejected(solver: NMPCSolver) -> None:
    scene = Scene(np.array([0.0, 0.0, 0.0, 0.5]), np.array([3.0, 0.0]), [[0.2, 0.1]], [0.3])
    with pytest.raises(InvalidParameterError, match="inside obstacle 0"):
        solver.solve(scene)


def test_theta_round_trip() -> None:
    scene = blocked_scene(2)
    again = Scene.from_theta(scene.theta)
    assert np.array_equal(again.theta, scene.theta) and again.n_obstacles == 3


def test_no_obstacles(problem: NMPCProblem, solver: NMPCSolver) -> None:
    scene = Scene(np.array([0.0, 0.0, 0.3, 0.5]), np.array([2.0, 1.0]), np.zeros((0, 2)), [])
    solution = solver.solve(scene)
    certificate = certify_nmpc(problem, scene, solution)
    assert solution.converged and certificate.kkt and solution.mu.shape == (10, 0)
    assert solution.objective == pytest.approx(problem.objective(solution.z, scene), rel=1e-9)
    result = RemovalNMPC(solver, ReachPredictor(problem)).solve(scene)
    assert result.outcome == "reduced" and result.kept == 0


def test_full_solution_feasible_and_kkt(problem: NMPCProblem, solver: NMPCSolver) -> None:
    scene = blocked_scene()
    solution = solver.solve(scene)
    certificate = certify_nmpc(problem, scene, solution)
    assert solution.converged and certificate.kkt, certificate.failures()
    g = problem.obstacle_values(solution.z, scene)
    assert g.max() <= 1e-6 and g[:, 0].max() > -1e-6  # the path obstacle is active
    assert solution.mu[:, 0].max() > 1e-3 and np.all(solution.mu[:, 1:] < 1e-6)
    states, inputs = problem.split(solution.z)
    assert np.allclose(problem.rollout(scene.initial_state, inputs), states, atol=1e-7)


def test_certificate_detects_collision_and_wrong_multipliers(
    problem: NMPCProblem, solver: NMPCSolver
) -> None:
    scene = blocked_scene()
    solution = solver.solve(scene)
    zero_mu = dataclasses.replace(solution, mu=np.zeros_like(solution.mu))
    assert not certify_nmpc(problem, scene, zero_mu).kkt  # the obstacle's price is missing
    states, inputs = problem.split(solution.z)
    states[4, :2] = scene.centres[0]
    crashed = dataclasses.replace(solution, z=problem.join(states, inputs))
    certificate = certify_nmpc(problem, scene, crashed)
    assert not certificate.feasible and certificate.worst_obstacle == 0
    assert violated_obstacles(problem, scene, crashed.z).tolist() == [True] + [False] * 4


def test_reach_radius_bounds_feasible_trajectories(problem: NMPCProblem) -> None:
    rng = np.random.default_rng(3)
    c = problem.config
    farthest = 0.0
    for _ in range(50):  # full speed (within the bound), random turning
        x = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(0, c.max_speed)])
        for _ in range(c.horizon):
            accel = min(c.max_accel, (c.max_speed - x[3]) / c.sampling_period)
            x = problem.step(x, [accel, rng.uniform(-1, 1) * c.max_turn_rate])
            assert x[3] <= c.max_speed + 1e-12
            farthest = max(farthest, float(np.linalg.norm(x[:2])))
    assert farthest <= problem.reach_radius()
    assert farthest > 0.5 * problem.reach_radius()


def test_braking_guess_is_consistent_and_stops(problem: NMPCProblem) -> None:
    scene = blocked_scene()
    guess = problem.braking_guess(scene)
    states, inputs = problem.split(guess)
    assert np.allclose(problem.rollout(scene.initial_state, inputs), states)
    assert states[-1, 3] == pytest.approx(0.0, abs=1e-12) and np.all(inputs[:, 0] <= 0)
    assert problem.obstacle_values(guess, scene).max() < 0  # collision-free from a clear start


# -- learned removal, verification and repair ------------------------------------------------


@pytest.mark.parametrize("merge", [None, "casadi"])
def test_wrong_prediction_is_repaired(
    problem: NMPCProblem, solver: NMPCSolver, merge: str | None
) -> None:
    scene = blocked_scene()

    def miss_the_active_one(s: Scene) -> np.ndarray:
        return np.zeros(s.n_obstacles, dtype=bool)

    pipeline = RemovalNMPC(solver, miss_the_active_one, PipelineConfig(merge=merge))
    result = pipeline.solve(scene)
    assert result.outcome == "repaired" and result.rounds >= 1 and result.predicted == 0
    assert result.success and result.certificate.feasible
    assert problem.obstacle_values(result.solution.z, scene).max() <= 1e-6
    if merge is None:
        assert result.certificate.kkt


def test_no_repair_rounds_falls_back_to_full(problem: NMPCProblem, solver: NMPCSolver) -> None:
    scene = blocked_scene()
    wrong = np.array([False, True, True, False, False])
    pipeline = RemovalNMPC(solver, lambda s: wrong, PipelineConfig(max_repair_rounds=0))
    result = pipeline.solve(scene)
    assert result.outcome == "fallback" and result.kept == scene.n_obstacles
    assert result.success and result.certificate.kkt


def test_failed_merge_falls_back_to_unmerged() -> None:
    """Starting inside a gap that LSE_β closes: the merged NLP is infeasible, the plain one not."""
    problem = NMPCProblem(NMPCConfig(horizon=10, sampling_period=0.15, beta=2.0))
    scene = Scene(
        np.array([1.6, 0.0, 0.0, 1.0]),
        np.array([3.5, 0.0]),
        [[1.6, 0.62], [1.6, -0.62]],
        [0.45] * 2,
    )
    keep_both = RemovalNMPC(
        NMPCSolver(problem), lambda s: np.ones(2, dtype=bool), PipelineConfig(merge="casadi")
    )
    result = keep_both.solve(scene)
    assert result.outcome == "unmerged" and result.solution.merge is None
    assert result.success and result.certificate.kkt


def test_bad_predictor_shape_rejected(solver: NMPCSolver) -> None:
    with pytest.raises(ConfigError, match="flags"):
        RemovalNMPC(solver, lambda s: np.ones(2, dtype=bool)).solve(blocked_scene())


def test_reduced_to_active_set_gives_the_full_answer(
    problem: NMPCProblem, solver: NMPCSolver
) -> None:
    scene = blocked_scene()
    full = solver.solve(scene)
    reduced = solver.solve(scene, keep=np.array([True, False, False, False, False]))
    assert certify_nmpc(problem, scene, reduced).kkt
    assert reduced.objective == pytest.approx(full.objective, rel=1e-7)
    assert np.allclose(reduced.z, full.z, atol=1e-5)


# -- log-sum-exp merge -----------------------------------------------------------------------


def test_lse_bounds_and_containment() -> None:
    rng = np.random.default_rng(0)
    g = rng.normal(size=(500, 7))
    for beta in (0.5, 5.0, 50.0):
        merged = lse(g, beta)
        assert np.all(merged >= g.max(axis=1) - 1e-12)
        assert np.all(merged <= g.max(axis=1) + lse_gap_bound(7, beta) + 1e-12)
        assert np.all(g[merged <= 0] <= 0)  # merged feasible ⊆ original feasible


def _free_fraction(beta: float | None, points: np.ndarray, centres: np.ndarray, radii: np.ndarray):
    g = radii**2 - np.sum((points[:, None, :] - centres[None]) ** 2, axis=-1)
    return g.max(axis=1) <= 0 if beta is None else lse(g, beta) <= 0


def test_lse_feasible_set_grows_to_the_original() -> None:
    axis = np.linspace(-2, 2, 161)
    points = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    centres = np.array([[-0.6, 0.0], [0.6, 0.1], [0.0, 0.9], [0.1, -1.0]])
    radii = np.array([0.5, 0.45, 0.4, 0.5])
    original = _free_fraction(None, points, centres, radii)
    differences = []
    for beta in (1.0, 4.0, 16.0, 64.0, 256.0):
        merged = _free_fraction(beta, points, centres, radii)
        assert not np.any(merged & ~original)  # containment on the grid
        differences.append(np.mean(original & ~merged))
    assert all(a > b for a, b in itertools.pairwise(differences))
    assert differences[0] > 0.1 and differences[-1] < 0.01


def test_lse_evaluator_matches_numpy_and_finite_differences() -> None:
    rng = np.random.default_rng(1)
    centres, radii = rng.uniform(-2, 2, (6, 2)), rng.uniform(0.2, 0.6, 6)
    evaluator = LSEEvaluator(beta=8.0, device="cpu")
    evaluator.set_obstacles(centres, radii)
    p = rng.uniform(-2, 2, (5, 2))
    g = radii**2 - np.sum((p[:, None] - centres[None]) ** 2, axis=-1)
    assert np.allclose(evaluator.value(p), lse(g, 8.0), atol=1e-12)
    grad, hess = evaluator.gradient(p), evaluator.hessian(p)
    step = 1e-6
    for i in range(2):
        shift = np.zeros(2)
        shift[i] = step
        fd_value = (evaluator.value(p + shift) - evaluator.value(p - shift)) / (2 * step)
        fd_grad = (evaluator.gradient(p + shift) - evaluator.gradient(p - shift)) / (2 * step)
        assert np.allclose(fd_value, grad[:, i], atol=1e-6)
        assert np.allclose(fd_grad, hess[:, :, i], atol=1e-5)
    weights = rng.uniform(0, 1, 5)
    assert np.allclose(evaluator.hessian(p, weights), weights[:, None, None] * hess)
    with pytest.raises(InvalidParameterError, match="m >= 1"):
        evaluator.set_obstacles(np.zeros((0, 2)), np.zeros(0))


def test_merged_answers_agree_and_are_feasible(problem: NMPCProblem, solver: NMPCSolver) -> None:
    scene = blocked_scene()
    keep = np.array([True, True, False, False, False])
    symbolic = solver.solve(scene, keep=keep, merge="casadi")
    batched = solver.solve(scene, keep=keep, merge="torch", device="cpu")
    assert symbolic.converged and batched.converged and batched.nu is not None
    assert np.allclose(symbolic.z, batched.z, atol=1e-6)
    certificate = certify_nmpc(problem, scene, batched)
    assert certificate.feasible and certificate.stationarity <= certificate.bounds["stationarity"]


def test_merged_gap_closes_as_beta_grows() -> None:
    """A 0.14 m gap between two discs: closed for small β (LSE ⊂ original), open for large β."""
    scene = Scene(
        np.array([0.0, 0.0, 0.0, 1.0]),
        np.array([3.5, 0.0]),
        [[1.6, 0.62], [1.6, -0.62]],
        [0.45] * 2,
    )
    objectives, clearances = [], []
    for beta in (2.0, 5.0, 20.0):
        problem = NMPCProblem(NMPCConfig(horizon=10, sampling_period=0.15, beta=beta))
        solver = NMPCSolver(problem)
        full, merged = solver.solve(scene), solver.solve(scene, merge="casadi")
        assert full.converged and merged.converged
        g = problem.obstacle_values(merged.z, scene)
        assert lse(g, beta).max() <= 1e-7 and g.max() < 0  # merged answer strictly inside
        objectives.append(merged.objective - full.objective)
        clearances.append(-g.max())
    # symmetric squeeze: both discs bind equally, so max g = -log(2)/β exactly where LSE = 0
    assert clearances[0] == pytest.approx(np.log(2) / 2.0, rel=1e-6)
    assert objectives[0] > objectives[1] > objectives[2] >= -1e-8
    assert objectives[2] == pytest.approx(0.0, abs=1e-6)  # β = 20: the gap is open again


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gpu_evaluator_and_solve_match_cpu(problem: NMPCProblem, solver: NMPCSolver) -> None:
    rng = np.random.default_rng(2)
    centres, radii = rng.uniform(-3, 3, (300, 2)), rng.uniform(0.2, 0.6, 300)
    p = rng.uniform(-3, 3, (10, 2))
    cpu, gpu = LSEEvaluator(20.0, "cpu"), LSEEvaluator(20.0, "cuda")
    for evaluator in (cpu, gpu):
        evaluator.set_obstacles(centres, radii)
    assert np.allclose(cpu.value(p), gpu.value(p), atol=1e-12)
    assert np.allclose(cpu.gradient(p), gpu.gradient(p), atol=1e-10)
    assert np.allclose(cpu.hessian(p), gpu.hessian(p), atol=1e-8)
    scene = blocked_scene()
    on_cpu = solver.solve(scene, merge="torch", device="cpu")
    on_gpu = solver.solve(scene, merge="torch", device="cuda")
    assert np.allclose(on_cpu.z, on_gpu.z, atol=1e-7)


# -- data, model, configs --------------------------------------------------------------------


def test_dataset_model_round_trip(problem: NMPCProblem, solver: NMPCSolver, tmp_path) -> None:
    scenario = ScenarioConfig()
    dataset = generate_dataset(problem, scenario, DatasetConfig(12, (4, 8), seed=5), solver)
    assert len(dataset) + dataset.dropped == 12 and len(dataset) >= 8
    assert any(a.any() for a in dataset.active)
    save_dataset(dataset, tmp_path)
    again = load_dataset(tmp_path / "nmpc_dataset.npz")
    assert [s.n_obstacles for s in again.scenes] == [s.n_obstacles for s in dataset.scenes]
    assert all(np.array_equal(a, b) for a, b in zip(again.active, dataset.active, strict=True))
    config = ModelConfig(d_model=8, heads=2, feedforward=16, layers=1, epochs=3, seed=1)
    model = train_model(again, problem, config)
    assert len(model.history) == 3 and 0 <= model.metrics["recall"] <= 1
    scene = sample_scene(problem, scenario, 7, seed=11)
    keep = TransformerPredictor(model, problem)(scene)
    assert keep.shape == (7,) and keep.dtype == np.bool_
    model.save(tmp_path / "model.pt", problem)
    loaded = load_model(tmp_path / "model.pt", problem)
    assert np.allclose(loaded.probabilities(problem, scene), model.probabilities(problem, scene))
    with pytest.raises(CheckpointError, match="another NMPC config"):
        load_model(tmp_path / "model.pt", NMPCProblem(NMPCConfig(horizon=12)))


def test_configs_load_and_reject_unknown_fields() -> None:
    for name in ("nmpc.yaml", "nmpc_smoke.yaml"):
        config = from_dict(BenchConfig, load_yaml(CONFIGS / name))
        assert config.problem.horizon >= 1 and "full" in config.methods
    with pytest.raises(ConfigError, match="unknown field"):
        from_dict(NMPCConfig, {"horizon": 5, "horizn": 3})
    with pytest.raises(ConfigError, match="beta"):
        NMPCConfig(beta=0.0)
    with pytest.raises(ConfigError, match="unknown NMPC method"):
        BenchConfig(methods=("full", "magic"))
