"""Honest timing of the benchmarks: every stage counted, wall time around the user's call,
instances round-robin (issue 14, item 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_bench_timing import FakeClock

import tmpc.robots
from tmpc.control.loop import PipelineConfig, TransformerMPC
from tmpc.experiments import clock as clock_module
from tmpc.experiments.clock import round_robin
from tmpc.experiments.sweep_setup import BlockContext
from tmpc.experiments.sweep_timing import METHODS, instance_rows, method_calls
from tmpc.learn.predictor import OraclePredictor
from tmpc.qp.analytic import AnalyticSolver
from tmpc.solvers import solve


def _upkie_instance() -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """Upkie, one θ with a non-empty active set, that set and a wrong (empty) one."""
    robot = tmpc.robots.load("upkie")
    for theta in robot.sample(60, seed=11):
        certificate = solve(robot.qp.instantiate(theta), "daqp").certificate
        assert certificate is not None
        if certificate.active.any():
            return robot, theta, certificate.active, np.zeros_like(certificate.active)
    raise AssertionError("no θ with an active row")


@pytest.mark.parametrize("hot", [False, True])
@pytest.mark.parametrize("guess", ["right", "wrong"])
def test_a_declined_analytic_attempt_stays_counted(monkeypatch, hot: bool, guess: str) -> None:
    """The analytic (kernel) call takes 1 s of a scripted clock, nothing else any time: its
    second is in ``Timing.solve`` whether it answered, or failed (then the QP is built and
    the reduced or hot full solve follows)."""
    robot, theta, active, empty = _upkie_instance()
    predicted = active if guess == "right" else empty
    predictor = OraclePredictor(theta[None], predicted[None])
    config = PipelineConfig(analytic=True, hot_fallback=hot, max_repair_rounds=0)
    pipeline = TransformerMPC(robot.qp, predictor, config=config)
    clock = FakeClock()
    monkeypatch.setattr(clock_module.time, "perf_counter", clock)
    kernel_call = AnalyticSolver.certified

    def slow_kernel(self: AnalyticSolver, *args: Any) -> Any:
        clock.now += 1.0
        return kernel_call(self, *args)

    monkeypatch.setattr(AnalyticSolver, "certified", slow_kernel)
    result = pipeline.solve(theta)
    assert (result.path == "analytic") == (guess == "right")  # no repair round: wrong fails
    assert result.timing.solve == pytest.approx(1.0)
    assert result.timing.total == pytest.approx(1.0)


def test_round_robin_interleaves_methods_and_never_repeats_an_instance(monkeypatch) -> None:
    """Warm-up on the last instances, then whole passes; each call alone on the clock."""
    clock = FakeClock()
    monkeypatch.setattr(clock_module.time, "perf_counter_ns", clock.ns)
    seen: dict[str, list[int]] = {"a": [], "b": [], "c": []}
    order: list[tuple[str, int]] = []

    def method(name: str, cost: float):
        def call(i: int) -> int:
            seen[name].append(i)
            order.append((name, i))
            clock.now += cost * (i + 1)
            return 10 * i

        return call

    calls = {"a": method("a", 1.0), "b": method("b", 2.0), "c": method("c", 3.0)}
    timed = round_robin(calls, n=4, repeats=3, warmup=2)
    for name in calls:
        # warm-up: instances 2, 3; then 3 passes in stream order: the call before any
        # instance was its predecessor in the (cyclic) stream, never itself
        assert seen[name] == [2, 3] + [0, 1, 2, 3] * 3
    assert [i for _, i in order[6:]] == [i for i in [0, 1, 2, 3] * 3 for _ in range(3)]
    firsts = [order[6 + 3 * k][0] for k in range(4)]
    assert firsts == ["a", "b", "c", "a"]  # the order rotates from one instance to the next
    for i in range(4):  # wall time of the call alone, one entry per pass
        assert timed["b"][i].ns == [round(2e9 * (i + 1))] * 3
        assert timed["b"][i].median() == (pytest.approx(2.0 * (i + 1)), 10 * i)


def _context(n: int = 4) -> BlockContext:
    """A sweep block on Upkie with oracle predictions (no trained model needed)."""
    robot = tmpc.robots.load("upkie")
    thetas = robot.sample(n, seed=3)
    solutions = [solve(robot.qp.instantiate(theta), "daqp") for theta in thetas]
    z = np.array([s.x for s in solutions])
    active = np.array([s.certificate.active for s in solutions])
    objective = np.array([s.certificate.objective for s in solutions])
    oracle = OraclePredictor(thetas, active, z)

    def pipeline(**config: Any) -> TransformerMPC:
        return TransformerMPC(robot.qp, oracle, config=PipelineConfig(**config))

    main = pipeline()
    return BlockContext(
        robot, thetas, z, objective, np.arange(n), main, pipeline(), pipeline(analytic=True),
        "fingerprint", main.adapter.sequence(main.settings),
        pipeline(analytic=True, hot_fallback=True),
    )  # fmt: skip


def test_every_sweep_method_is_wall_time_around_its_call(monkeypatch) -> None:
    """Work outside the pipeline's stage timers (here 1 s of a scripted clock) is counted:
    ``time`` is the wall time of the call, not ``Timing.total``."""
    ctx = _context()
    clock = FakeClock()
    monkeypatch.setattr(clock_module.time, "perf_counter", clock)
    monkeypatch.setattr(clock_module.time, "perf_counter_ns", clock.ns)
    for pipeline in (ctx.pipeline, ctx.oracle, ctx.analytic, ctx.analytic_hot):
        solve_stages = pipeline.solve

        def slow(theta: Any, solve_stages: Any = solve_stages) -> Any:
            clock.now += 1.0  # e.g. argument checks and result objects
            return solve_stages(theta)

        monkeypatch.setattr(pipeline, "solve", slow)
    timed = round_robin(method_calls(ctx), 4, 1)
    rows = [row for i in range(4) for row in instance_rows(ctx, i, timed)]
    for row in rows:
        assert row["certified"], row
        if row["method"] in ("tmpc", "oracle", "kkt", "kkt_hot"):
            assert row["time"] == pytest.approx(1.0)
            assert row["t_inference"] + row["t_solve"] + row["t_full"] == 0.0
        elif row["method"] != "tmpc_paper":
            assert row["time"] == 0.0
            assert row["dz"] < 1e-6
    assert {row["method"] for row in rows} == set(METHODS)


def test_hot_methods_start_from_the_previous_instance_of_the_stream() -> None:
    """The hot workspace's previous QP is always the previous instance's, never its own."""
    ctx = _context()
    assert ctx.sequence is not None
    solved: list[float] = []
    sequence_solve = ctx.sequence.solve

    def recording(qp: Any, *args: Any) -> Any:
        solved.append(float(qp.q @ qp.q))
        return sequence_solve(qp, *args)

    ctx.sequence.solve = recording  # type: ignore[method-assign]
    round_robin({"full_hot": method_calls(ctx)["full_hot"]}, 4, 3, warmup=1)
    keys = [float(q @ q) for q in (ctx.pipeline.qp.instantiate(t).q for t in ctx.thetas)]
    assert solved == [keys[3]] + keys * 3


def test_a_stored_block_is_keyed_by_its_models_and_dataset(tmp_path: Path) -> None:
    from tmpc.experiments.sweep_setup import SweepSettings, block_key

    config = SweepSettings(data_dir=tmp_path / "datasets", model_dir=tmp_path / "models")
    model = tmp_path / "models" / "closed_loop" / "upkie" / "transformer" / "model.json"
    model.parent.mkdir(parents=True)
    model.write_text('{"weights": 1}')
    first = block_key("settings", config, "closed_loop", "upkie")
    assert block_key("settings", config, "closed_loop", "upkie") == first
    assert block_key("settings", config, "iid", "upkie") != first  # no models there
    assert block_key("other settings", config, "closed_loop", "upkie") != first
    model.write_text('{"weights": 2}')  # a retrained model re-measures its blocks
    assert block_key("settings", config, "closed_loop", "upkie") != first
