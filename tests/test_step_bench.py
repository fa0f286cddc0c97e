"""The step benchmark (``tmpc bench step``): streams, lean baselines, summaries, figure."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import toy_robot

import tmpc.robots
from tmpc.datasets.generate import generate
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.errors import ConfigError, InvalidParameterError
from tmpc.experiments import step_bench
from tmpc.experiments.lean_baselines import (
    AdapterHot,
    Checked,
    LeanDaqp,
    TinyMpcHover,
    relative_dz,
    tinympc_available,
)
from tmpc.experiments.step_bench import Method, StepSettings, summarise, time_stream
from tmpc.experiments.streams import Stream, dataset_stream, switch_stream
from tmpc.qp.range_space_data import shift_map
from tmpc.solvers import solve


def _exact(robot: Any, thetas: np.ndarray) -> np.ndarray:
    return np.array([solve(robot.qp.instantiate(theta), "daqp").x for theta in thetas])


@pytest.mark.parametrize("robot_name", ["upkie", "crazyflie", "atlas"])
def test_lean_and_adapter_baselines_find_the_exact_optimum(robot_name: str) -> None:
    robot = tmpc.robots.load(robot_name)
    thetas = robot.sample(8, seed=2)
    z_star = _exact(robot, thetas)
    for method in (LeanDaqp(robot.qp, True), LeanDaqp(robot.qp, False),
                   AdapterHot(robot.qp, "daqp"), AdapterHot(robot.qp, "qpoases")):  # fmt: skip
        for theta, z in zip(thetas, z_star, strict=True):
            checked = method.check(theta, method.solve(theta), z)
            assert checked.certified
            assert checked.dz < 1e-6


def test_lean_daqp_maps_theta_to_the_adapters_vectors_and_checks_honestly() -> None:
    """The affine map gives DAQP's (f, bupper, blower) of the instantiated QP; a wrong
    answer is neither certified nor close."""
    from tmpc.qp.twosided import to_two_sided
    from tmpc.solvers.daqp_ import daqp_arrays

    robot = tmpc.robots.load("crazyflie")
    lean = LeanDaqp(robot.qp, hot=True)
    theta = robot.sample(1, seed=5)[0]
    qp = robot.qp.instantiate(theta)
    _, bupper, blower, _ = daqp_arrays(qp, to_two_sided(qp))
    for got, expected in zip(lean._vectors(theta), (qp.q, bupper, blower), strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    x, flag, info = lean.solve(theta)
    z_star = _exact(robot, theta[None])[0]
    wrong = lean.check(theta, (x + 0.1, flag, info), z_star)
    assert not wrong.certified and wrong.dz == pytest.approx(0.1 / max(1, np.abs(z_star).max()))
    assert lean.check(theta, (x, -4, {"iterations": 3}), z_star) == Checked(False, np.inf, "", 3)


def test_relative_dz() -> None:
    assert relative_dz(np.array([1.0, 2.5]), np.array([1.0, 2.0])) == pytest.approx(0.25)
    assert relative_dz(np.array([0.1]), np.array([0.0])) == pytest.approx(0.1)
    assert relative_dz(None, np.zeros(2)) == np.inf


def _toy_dataset(folder: Path, sampler: str) -> None:
    cfg = GenerationConfig(n=60, chunk_size=20, fallback_solvers=(), sampler=sampler,
                           episode_steps=10)  # fmt: skip
    generate(RobotSpec("toy_robot:load"), folder, cfg, quiet=True)


def test_closed_loop_stream_is_the_test_episodes_in_time_order(tmp_path: Path) -> None:
    _toy_dataset(tmp_path / "closed_loop" / "toy", "closed_loop")
    stream = dataset_stream(tmp_path, "toy", "closed_loop", n=100)
    robot = toy_robot.load()
    assert len(stream) == 10  # 20 % of 6 episodes of 10 steps: one episode
    for i in range(len(stream) - 1):  # θ_{t+1} = step(θ_t, u_0*): consecutive time steps
        expected = robot.step(stream.thetas[i, :2], stream.z_star[i, :1])
        np.testing.assert_allclose(stream.thetas[i + 1, :2], expected, atol=1e-12)
    assert set(stream.segment) == {"all"}
    shutil.copytree(tmp_path / "closed_loop" / "toy", tmp_path / "iid" / "toy")
    with pytest.raises(ConfigError, match="holds closed_loop data, not iid"):
        dataset_stream(tmp_path, "toy", "iid", 5)


def test_switch_stream_changes_the_reference_and_labels_the_first_step() -> None:
    robot = toy_robot.load()
    steps = round(1.0 / robot.sampling_period)
    stream = switch_stream(robot, 3 * steps - 2, switch_period=1.0, seed=4)
    reference = stream.thetas[:, 2]
    changes = np.flatnonzero(np.diff(reference) != 0) + 1
    np.testing.assert_array_equal(changes, [steps, 2 * steps])
    assert list(np.flatnonzero(stream.segment == "switch")) == [0, steps, 2 * steps]
    for theta, z in zip(stream.thetas, stream.z_star, strict=True):
        qp = robot.qp.instantiate(theta)
        np.testing.assert_allclose(z, solve(qp, "daqp").x, atol=1e-9)
    with pytest.raises(ConfigError, match="no reference"):
        switch_stream(tmpc.robots.load("atlas"), 5, 1.0)


def _stream(n: int = 5) -> Stream:
    thetas = np.arange(2.0 * n).reshape(n, 2)
    return Stream("toy", "iid", thetas, thetas.copy(), np.array(["all"] * n))


def test_time_stream_checks_every_call_and_keeps_what_a_method_overwrites() -> None:
    """A stateful method's answer is copied right after its call: the check sees each
    call's own answer, not the last one."""
    buffer = np.zeros(2)

    def overwriting(theta: np.ndarray) -> np.ndarray:
        buffer[:] = theta
        return buffer

    def check(theta: Any, kept: Any, z_star: Any) -> Checked:
        return Checked(True, relative_dz(kept, z_star), "")

    methods = [
        Method("daqp_hot", overwriting, check, keep=lambda answer: answer.copy()),
        Method("tmpc_step", lambda theta: theta + 1.0, lambda t, a, z: Checked(
            bool(a[0] > 3), relative_dz(a, z), "previous" if a[0] > 3 else "fallback")),
    ]  # fmt: skip
    settings = StepSettings(n_instances=5, repeats=2, warmup=1)
    calls = time_stream(_stream(), methods, settings)
    assert len(calls) == 2 * 5 * 2
    hot = calls[calls["method"] == "daqp_hot"]
    assert hot["dz"].max() == 0.0  # without the copy every call would see the last θ
    table = summarise(calls, "toy", "iid")
    row = table.set_index("method").loc["tmpc_step"]
    assert (row["n"], row["calls"], row["certified"]) == (5, 10, 0.6)  # a[0] = 1, 3, 5, 7, 9
    assert (row["share_previous"], row["share_fallback"]) == (0.6, 0.4)
    assert row["max_dz"] == pytest.approx(1.0)  # |z − z*| = 1 over max(1, |z*|) = 1 at θ_0
    assert "share_previous" not in table.columns or np.isnan(
        table.set_index("method").loc["daqp_hot", "share_previous"]
    )


def test_summarise_reports_each_segment_apart() -> None:
    calls = pd.DataFrame({
        "method": ["m"] * 4, "instance": [0, 1, 2, 3], "segment": ["switch", "track"] * 2,
        "us": [10.0, 1.0, 30.0, 2.0], "certified": [True] * 4, "dz": [0.0] * 4,
        "candidate": ["m"] * 4, "iterations": [1, 2, 3, 4],
    })  # fmt: skip
    table = summarise(calls, "upkie", "closed_loop_switch").set_index("segment")
    assert list(table.index) == ["all", "switch", "track"]
    assert table.loc["switch", "median_us"] == 20.0 and table.loc["track", "n"] == 2
    assert table.loc["all", "p99_us"] == pytest.approx(np.percentile([10, 1, 30, 2], 99))


def test_step_settings_reject_unknown_names() -> None:
    with pytest.raises(ConfigError, match="protocols must be among"):
        StepSettings(protocols=("closedloop",))
    with pytest.raises(ConfigError, match="methods must be among"):
        StepSettings(methods=("daqp",))
    with pytest.raises(ConfigError, match="switch_period"):
        StepSettings(switch_period=0.0)


def test_run_step_writes_the_table_and_its_run_file(tmp_path: Path, monkeypatch) -> None:
    _toy_dataset(tmp_path / "iid" / "toy", "random")
    monkeypatch.setattr(step_bench, "_robot", lambda path: toy_robot.load())
    settings = StepSettings(
        robots=("toy",), protocols=("iid", "closed_loop_switch"), n_instances=12, repeats=2,
        warmup=2, switch_period=0.5, data_dir=tmp_path, out=tmp_path / "results",
        methods=("daqp_lean_hot", "daqp_lean_cold", "daqp_hot"), quiet=True,
    )  # fmt: skip
    table = step_bench.run_step(settings)
    written = pd.read_csv(tmp_path / "results" / "step.csv")
    assert list(written.columns[: len(step_bench.COLUMNS)]) == list(step_bench.COLUMNS)
    keys = list(zip(written["protocol"], written["segment"], written["method"], strict=True))
    assert keys[:4] == [
        ("iid", "all", "daqp_lean_hot"), ("iid", "all", "daqp_lean_cold"),
        ("iid", "all", "daqp_hot"), ("iid", "hard", "daqp_lean_hot"),
    ]  # fmt: skip
    assert {"all", "hard", "switch", "track"} <= set(written["segment"])
    for protocol, segment in {(p, s) for p, s, _ in keys}:  # every method on every segment
        assert {m for p, s, m in keys if (p, s) == (protocol, segment)} == set(settings.methods)
    assert written["median_iterations"].notna().all()
    assert (written["certified"] == 1.0).all() and (written["max_dz"] < 1e-6).all()
    assert (written["p99_us"] >= written["median_us"]).all() and len(table) == len(written)
    run = json.loads((tmp_path / "results" / "step_run" / "run.json").read_text())
    assert run["command"] == "tmpc bench step" and run["config"]["n_instances"] == 12


@pytest.mark.skipif(not tinympc_available(), reason="TinyMPC's Python package is not installed")
def test_tinympc_solves_the_crazyflie_hover_problem_approximately() -> None:
    robot = tmpc.robots.load("crazyflie")
    tiny = TinyMpcHover(robot)
    theta = robot.theta(robot.equilibrium, np.array([0.1, 0.0, 0.0]))
    z_star = _exact(robot, theta[None])[0]
    for _ in range(3):  # warm-started from its previous solve
        checked = tiny.check(theta, tiny.solve(theta), z_star)
    assert not checked.certified
    assert checked.dz < 0.05
    with pytest.raises(ConfigError):
        TinyMpcHover(tmpc.robots.load("upkie"))


def test_step_figure_draws_each_present_panel(tmp_path: Path) -> None:
    from tmpc.outputs.figures.catalog import Tables
    from tmpc.outputs.figures.step_latency import plan, step_figure
    from tmpc.outputs.schemas import Inputs

    rows = [
        {"robot": robot, "protocol": protocol, "segment": "all", "method": method,
         "calls": 10, "median_us": 10.0 + k, "p99_us": 30.0 + k, "certified": 1.0}
        for robot in ("upkie", "atlas") for protocol in ("closed_loop", "iid")
        for k, method in enumerate(("daqp_lean_hot", "tmpc_step"))
    ]  # fmt: skip
    figure = step_figure(pd.DataFrame(rows))
    assert [axis.get_title().split("\n")[0] for axis in figure.axes] == [
        "closed-loop test episodes", "i.i.d. test split",
    ]  # fmt: skip
    assert len(figure.axes[0].patches) == 4  # 2 robots × 2 methods
    (planned,) = plan(Tables(Inputs(tmp_path, tmp_path)))
    assert planned.draw is None and "step.csv" in planned.note


def test_bad_theta_reaches_the_user_as_an_error() -> None:
    robot = tmpc.robots.load("upkie")
    with pytest.raises(InvalidParameterError):
        AdapterHot(robot.qp, "daqp").solve(np.full(robot.qp.n_params, np.nan))


@pytest.mark.parametrize("use_previous", [True, False])
def test_tmpc_step_methods_are_checked_and_report_their_candidates(use_previous: bool) -> None:
    """With oracle predictions: every answer certified and exact; without the previous-step
    candidate every step is the prediction's, with it most closed-loop steps are the
    previous step's shifted set."""
    from tmpc.control.step import StepController
    from tmpc.learn.predictor import OraclePredictor

    robot = toy_robot.load()
    stream = switch_stream(robot, 30, switch_period=1.0, seed=1)
    active = np.array(
        [solve(robot.qp.instantiate(theta), "daqp").certificate.active for theta in stream.thetas]
    )
    controller = StepController(
        robot.qp, OraclePredictor(stream.thetas, active), nu=1, use_previous=use_previous
    )
    name = "tmpc_step" if use_previous else "tmpc_step_transformer_only"
    method = step_bench._tmpc_method(name, controller)
    settings = StepSettings(n_instances=30, repeats=2, warmup=0)
    table = summarise(time_stream(stream, [method], settings), "toy", "closed_loop_switch")
    row = table.set_index("segment").loc["all"]
    assert row["certified"] == 1.0 and row["max_dz"] < 1e-9
    if use_previous:
        assert row["share_previous"] > 0.5
    else:
        assert (row["share_predicted"], row["share_previous"]) == (1.0, 0.0)


def test_hard_steps_are_those_the_shifted_previous_set_does_not_answer() -> None:
    robot = toy_robot.load()
    stream = switch_stream(robot, 30, 0.5, seed=1)
    hard = stream.hard(robot.qp)
    sets = stream.active_sets(robot.qp)
    shift = shift_map(robot.qp.rows)
    assert hard[0] and hard.dtype == bool
    for i in range(1, len(stream)):
        assert hard[i] == (stream.starts()[i] or not np.array_equal(sets[i], sets[i - 1][shift]))
    assert hard[stream.segment == "switch"].any() and not hard.all()


def test_summarise_gives_flag_segments_on_the_same_steps_for_every_method() -> None:
    calls = pd.DataFrame({
        "method": ["a", "b"] * 4, "instance": [0, 0, 1, 1, 2, 2, 3, 3], "segment": ["all"] * 8,
        "us": [1.0, 2.0, 9.0, 3.0, 1.0, 2.0, 1.0, 2.0], "certified": [True] * 8, "dz": [0.0] * 8,
        "candidate": ["a", "b"] * 4, "iterations": [0, 4, 3, 5, 0, 4, 0, 4],
        "hard": [False, False, True, True, False, False, False, False],
        "start": [True, True, False, False, False, False, False, False],
    })  # fmt: skip
    table = summarise(calls, "toy", "closed_loop").set_index(["segment", "method"])
    assert table.loc[("hard", "a"), "median_us"] == 9.0 and table.loc[("hard", "b"), "n"] == 1
    assert table.loc[("start", "a"), "median_us"] == 1.0
    assert table.loc[("all", "b"), "max_iterations"] == 5.0
