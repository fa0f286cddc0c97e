"""Tests of the dataset generator (``tmpc data``) on a toy double integrator.

The toy robot (``tests/toy_robot.py``) is importable by worker processes and
Dask workers, like a real robot module; the registry robots are exercised by
the error tests and by the real ``tmpc data`` runs.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import toy_robot

from tmpc.cli.main import main
from tmpc.datasets.card import active_set_statistics
from tmpc.datasets.chunkfile import read_chunk
from tmpc.datasets.chunks import chunk_seed, plan_chunks
from tmpc.datasets.generate import generate
from tmpc.datasets.spec import GenerationConfig, RobotSpec
from tmpc.datasets.store import ARRAYS, EXTRA_ARRAYS, load_arrays, load_dataset, write_chunk
from tmpc.errors import ConfigError, SolverNotAvailableError
from tmpc.qp.certificate import certify

TOY = RobotSpec("toy_robot:load")


def config(**fields: object) -> GenerationConfig:
    """A small config: 60 instances in chunks of 25 (the last one partial), DAQP only."""
    values: dict[str, object] = {"n": 60, "chunk_size": 25, "fallback_solvers": ()}
    values.update(fields)
    return GenerationConfig(**values)  # type: ignore[arg-type]


def chunk_bytes(folder: Path) -> dict[str, bytes]:
    """The bytes of every chunk archive and of dataset.json."""
    files = [*sorted((folder / "chunks").glob("chunk_*.npz")), folder / "dataset.json"]
    return {f.name: f.read_bytes() for f in files}


def test_stored_instances_are_certified_optima(tmp_path: Path) -> None:
    report = generate(TOY, tmp_path / "d", config(), quiet=True)
    data = load_dataset(tmp_path / "d")
    assert (report.stored, report.failed, len(data)) == (60, 0, 60)
    np.testing.assert_array_equal(data.index, np.arange(60))
    robot = toy_robot.load()
    # θ of chunk 1 is the robot's sampler at the chunk's own seed
    np.testing.assert_array_equal(data.theta[25:50], robot.sample(25, chunk_seed(0, 1)))
    for i in range(len(data)):
        qp = robot.qp.instantiate(data.theta[i])
        certificate = certify(qp, data.z[i], data.y[i])
        assert certificate.optimal
        np.testing.assert_array_equal(certificate.active, data.active[i])
        np.testing.assert_array_equal(certificate.strongly_active, data.strongly_active[i])
        assert data.objective[i] == pytest.approx(qp.objective(data.z[i]))
    assert set(data.solver) == {"daqp"}
    assert data.active.any(axis=1).mean() > 0.5  # the toy's box is informative
    extra = load_arrays(tmp_path / "d", EXTRA_ARRAYS)
    np.testing.assert_array_equal(extra["attempts"], 1)
    meta = json.loads((tmp_path / "d" / "dataset.json").read_text())
    assert meta["robot"] == "toy" and meta["generation"]["n"] == 60
    assert meta["row_labels"][0] == "u upper @k=0"
    for name in ("card.json", "card.md", "run.json", "failures.json"):
        assert (tmp_path / "d" / name).exists()


@pytest.mark.parametrize("solver", ["piqp", "cvxopt"])
def test_labels_do_not_depend_on_the_solver(tmp_path: Path, solver: str) -> None:
    # without tmpc.qp.polish a few of these 200 interior-point answers get other labels
    generate(TOY, tmp_path / "daqp", config(n=200, chunk_size=100), quiet=True)
    generate(TOY, tmp_path / solver, config(n=200, chunk_size=100, solver=solver), quiet=True)
    exact, other = load_dataset(tmp_path / "daqp"), load_dataset(tmp_path / solver)
    assert set(other.solver) == {solver}
    np.testing.assert_array_equal(other.active, exact.active)
    np.testing.assert_allclose(other.z, exact.z, atol=1e-5)  # unpolished answers: 1e-6 level


def test_equilibrium_has_empty_active_sets(tmp_path: Path) -> None:
    spec = RobotSpec("toy_robot:load", {"position_range": 0.0, "velocity_range": 0.0})
    report = generate(spec, tmp_path / "d", config(n=10), quiet=True)
    data = load_dataset(tmp_path / "d")
    np.testing.assert_allclose(data.z, 0.0, atol=1e-12)
    assert not data.active.any()
    stats = report.card["active_sets"]
    assert (stats["fraction_empty"], stats["distinct_active_sets"]) == (1.0, 1)


class InterruptError(Exception):
    """Stands for a crash or Ctrl-C in the middle of a run."""


def test_interrupted_run_resumes_to_identical_files(tmp_path: Path) -> None:
    generate(TOY, tmp_path / "whole", config(), quiet=True)
    written: list[int] = []

    def stop_after_two(result: object) -> None:
        written.append(1)
        if len(written) == 2:
            raise InterruptError

    with pytest.raises(InterruptError):
        generate(TOY, tmp_path / "part", config(), quiet=True, on_chunk=stop_after_two)
    assert len(list((tmp_path / "part" / "chunks").glob("chunk_*.npz"))) == 2
    # a chunk half-written by a killed process is left as a hidden temporary file
    stale = tmp_path / "part" / "chunks" / ".chunk_000000050.npz.999.tmp"
    stale.write_bytes(b"garbage")
    report = generate(TOY, tmp_path / "part", config(), quiet=True)
    assert (report.resumed, report.chunks_reused, report.chunks_written) == (True, 2, 1)
    assert not stale.exists()
    assert chunk_bytes(tmp_path / "part") == chunk_bytes(tmp_path / "whole")
    again = generate(TOY, tmp_path / "part", config(), quiet=True)  # complete: nothing to do
    assert (again.chunks_written, again.stored) == (0, 60)


def test_resume_with_another_config_is_refused(tmp_path: Path) -> None:
    generate(TOY, tmp_path / "d", config(n=30), quiet=True)
    with pytest.raises(ConfigError, match=r"generation\.n: 30 there, 40 now.*another --out"):
        generate(TOY, tmp_path / "d", config(n=40), quiet=True)
    other_robot = RobotSpec("toy_robot:load", {"horizon": 4})
    with pytest.raises(ConfigError, match=r"robot_config\.horizon"):
        generate(other_robot, tmp_path / "d", config(n=30), quiet=True)


def test_fallback_solver_certifies_what_the_first_does_not(tmp_path: Path) -> None:
    report = generate(
        TOY, tmp_path / "d", config(solver="toy_zero", fallback_solvers=("daqp",)), quiet=True
    )
    data = load_dataset(tmp_path / "d")
    assert report.stored == 60 and set(data.solver) == {"daqp"}
    np.testing.assert_array_equal(load_arrays(tmp_path / "d", ["attempts"])["attempts"], 2)
    assert report.card["certificates"]["needed_fallback"] == 60


def test_uncertified_instances_are_reported_never_stored(tmp_path: Path) -> None:
    report = generate(TOY, tmp_path / "d", config(n=12, solver="toy_zero"), quiet=True)
    assert (report.stored, report.failed) == (0, 12)
    assert len(load_dataset(tmp_path / "d")) == 0
    failures = json.loads((tmp_path / "d" / "failures.json").read_text())
    assert [f["index"] for f in failures] == list(range(12))
    attempt = failures[0]["attempts"][0]
    assert attempt["solver"] == "toy_zero" and attempt["status"] == "uncertified"
    assert any("dual residual" in reason for reason in attempt["reasons"])
    assert report.card["failures"]["count"] == 12
    assert "failed (not stored): 12" in (tmp_path / "d" / "card.md").read_text()


def test_closed_loop_instances_follow_the_dynamics(tmp_path: Path) -> None:
    cfg = config(n=50, chunk_size=20, sampler="closed_loop", episode_steps=10)
    generate(TOY, tmp_path / "d", cfg, quiet=True)
    data = load_dataset(tmp_path / "d")
    robot = toy_robot.load()
    assert len(data) == 50
    np.testing.assert_array_equal(data.theta[:, 2], 0.0)  # default reference
    starts = robot.initial_states(2, chunk_seed(0, 0))  # chunk 0 holds episodes 0 and 1
    np.testing.assert_array_equal(data.theta[[0, 10], :2], starts)
    episode_starts = {0, 10, 20, 30, 40}  # every 10 steps; chunks hold whole episodes
    for i in range(49):
        expected = robot.step(data.theta[i, :2], data.z[i, :1])  # θ_{t+1} = step(θ_t, u_0*)
        jump = np.abs(data.theta[i + 1, :2] - expected).max()
        assert (jump > 1e-3) if i + 1 in episode_starts else (jump < 1e-12)
    assert data.protocol == "closed_loop"
    np.testing.assert_array_equal(data.episodes, np.arange(50) // 10)
    np.testing.assert_array_equal(data.steps, np.arange(50) % 10)


def test_closed_loop_split_keeps_every_episode_in_one_part(tmp_path: Path) -> None:
    cfg = config(n=200, chunk_size=20, sampler="closed_loop", episode_steps=10)
    generate(TOY, tmp_path / "d", cfg, quiet=True)
    data = load_dataset(tmp_path / "d")
    split = data.split(0)
    parts = [set(data.episodes[p].tolist()) for p in (split.train, split.validation, split.test)]
    assert [len(p) for p in parts] == [14, 2, 4]  # 70/10/20 % of the 20 episodes
    assert not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
    assert sorted(np.concatenate([split.train, split.validation, split.test])) == list(range(200))


def test_the_card_gives_the_empty_share_of_shorter_episodes(tmp_path: Path) -> None:
    from tmpc.datasets.card import build_card

    cfg = config(n=200, chunk_size=20, sampler="closed_loop", episode_steps=10)
    generate(TOY, tmp_path / "d", cfg, quiet=True)
    data, episodes = load_dataset(tmp_path / "d"), build_card(tmp_path / "d")["episodes"]
    assert (episodes["episode_steps"], episodes["episodes"]) == (10, 20)
    shares = episodes["empty_share_if_steps"]
    assert list(shares) == ["1", "5", "10"]
    empty = ~data.active.any(axis=1)
    assert shares["10"] == pytest.approx(empty.mean())
    assert shares["1"] == pytest.approx(empty[data.steps == 0].mean())


def test_closed_loop_chunks_must_hold_whole_episodes() -> None:
    with pytest.raises(ConfigError, match=r"chunk_size \(25\) must be a multiple of episode_steps"):
        config(n=50, chunk_size=25, sampler="closed_loop", episode_steps=10)


def test_an_iid_split_with_distinct_groups_is_the_instance_split() -> None:
    from tmpc.datasets.store import split_indices

    plain, grouped = split_indices(97, 3), split_indices(97, 3, groups=np.arange(97) * 2)
    for part in ("train", "validation", "test"):
        np.testing.assert_array_equal(getattr(plain, part), getattr(grouped, part))


def test_closed_loop_episode_ends_at_an_uncertified_step(tmp_path: Path) -> None:
    cfg = config(n=20, chunk_size=20, sampler="closed_loop", episode_steps=10, solver="toy_zero")
    report = generate(TOY, tmp_path / "d", cfg, quiet=True)
    assert (report.stored, report.failed) == (0, 2)  # the first step of each episode
    assert report.card["instances"]["closed_loop_steps_lost"] == 18
    failures = json.loads((tmp_path / "d" / "failures.json").read_text())
    assert [f["index"] for f in failures] == [0, 10]


def test_process_workers_and_dask_cluster_give_the_local_result(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    cfg = config(n=40, chunk_size=10)
    generate(TOY, tmp_path / "local", cfg, quiet=True)
    generate(TOY, tmp_path / "pool", cfg, quiet=True, workers=2)
    # A real scheduler on loopback TCP with two worker processes (they import
    # toy_robot and rebuild the robot from its spec, as remote workers would).
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        generate(TOY, tmp_path / "dask", cfg, quiet=True, scheduler=cluster.scheduler_address)
    assert chunk_bytes(tmp_path / "pool") == chunk_bytes(tmp_path / "local")
    assert chunk_bytes(tmp_path / "dask") == chunk_bytes(tmp_path / "local")


def test_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    dask = pytest.importorskip("dask")
    with (
        dask.config.set({"distributed.comm.timeouts.connect": "1s"}),
        pytest.raises(ConfigError, match="cannot reach the Dask scheduler"),
    ):
        generate(TOY, tmp_path / "d", config(n=10), quiet=True, scheduler="tcp://127.0.0.1:1")


def test_chunks_cover_the_instances_once() -> None:
    tasks = plan_chunks(TOY, config(n=60, chunk_size=25))
    assert [(t.chunk, t.first, t.count) for t in tasks] == [(0, 0, 25), (1, 25, 25), (2, 50, 10)]
    assert chunk_seed(0, 1) == int(
        np.random.SeedSequence(0).spawn(2)[1].generate_state(1, dtype=np.uint32)[0]
    )


def test_write_chunk_is_deterministic_and_readable(tmp_path: Path) -> None:
    arrays = {"index": np.arange(3), "solver": np.array(["daqp", "piqp", "daqp"])}
    write_chunk(tmp_path / "a.npz", arrays)
    write_chunk(tmp_path / "b.npz", arrays)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as archive:
        np.testing.assert_array_equal(archive["solver"], arrays["solver"])
    read, verified = read_chunk(tmp_path / "a.npz")  # its checksum travels with it
    assert verified and read.keys() == arrays.keys()
    assert list(tmp_path.iterdir()) != [] and not list(tmp_path.glob(".*"))


def test_active_set_statistics_known_answer() -> None:
    active = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=bool)
    strong = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0]], dtype=bool)
    stats = active_set_statistics(active, ["a", "b", "c"], strong, top=2)
    assert stats["fraction_empty"] == 0.25
    assert (stats["mean_active"], stats["max_active"]) == (1.0, 2)
    assert stats["fraction_rows_inactive"] == pytest.approx(1 - 1 / 3)
    assert (stats["distinct_active_sets"], stats["active_sets_seen_once"]) == (3, 2)
    assert stats["most_frequent_sets"][0] == {"count": 2, "fraction": 0.5, "size": 1, "rows": ["a"]}
    assert [r["frequency"] for r in stats["row_frequency"]] == [0.75, 0.25, 0.0]
    assert stats["rows_never_active"] == 1
    assert stats["mean_weakly_active"] == 0.25


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="n must be a positive integer"):
        GenerationConfig(n=0)
    with pytest.raises(ConfigError, match="sampler"):
        GenerationConfig(sampler="grid")  # type: ignore[arg-type]
    with pytest.raises(SolverNotAvailableError, match="nosuch"):
        GenerationConfig(solver="nosuch").check_solvers()


def test_dataset_arrays_are_documented(tmp_path: Path) -> None:
    generate(TOY, tmp_path / "d", config(n=5), quiet=True)
    with np.load(next((tmp_path / "d" / "chunks").glob("*.npz"))) as archive:
        assert set(archive.files) == set(ARRAYS) | set(EXTRA_ARRAYS)


# --- the command line -------------------------------------------------------------------


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(["data", *args])
    captured = capsys.readouterr()
    return code, captured.out + captured.err


def test_cli_generates_from_options_and_yaml(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    options = ["--robot", "toy_robot:load", "--n", "30", "--chunk-size", "10"]
    code, out = run_cli(
        capsys, *options, "--override", "horizon=4", "--fallback-solvers", "", "--workers", "1",
        "--out", str(tmp_path / "a"),
    )  # fmt: skip
    assert code == 0 and "30 certified instances stored" in out
    meta = json.loads((tmp_path / "a" / "dataset.json").read_text())
    assert meta["robot_config"]["horizon"] == 4 and meta["generation"]["fallback_solvers"] == []
    yaml_file = tmp_path / "data.yaml"
    yaml_file.write_text(
        "robot: toy_robot:load\nrobot_config: {horizon: 4}\nn: 30\nchunk_size: 10\n"
        "fallback_solvers: []\n"
    )
    cards = tmp_path / "results" / "datasets"
    code, _ = run_cli(
        capsys, "--config", str(yaml_file), "--quiet", "--out", str(tmp_path / "b"),
        "--card-copy", str(cards),
    )  # fmt: skip
    assert code == 0
    assert chunk_bytes(tmp_path / "b") == chunk_bytes(tmp_path / "a")
    copied = json.loads((cards / "toy.json").read_text())
    assert copied == json.loads((tmp_path / "b" / "card.json").read_text())
    assert (cards / "toy.md").read_text() == (tmp_path / "b" / "card.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "nosuch"], "unknown robot 'nosuch'"),
        (["--robot", "crazyflie", "--override", "nosuch=1"], "unknown override(s) nosuch"),
        (["--robot", "toy_robot:load", "--override", "horizon"], "must read key=value"),
        (["--robot", "toy_robot:load", "--override", "nosuch=1"], "unknown override"),
        (["--robot", "toy_robot:load", "--override", "horizon=two"], "must be an integer"),
        (["--robot", "toy_robot:load", "--n", "0"], "n must be a positive integer"),
        (["--robot", "toy_robot:load", "--n", "-5"], "n must be a positive integer"),
        (["--robot", "toy_robot:nosuch"], "cannot import the robot factory"),
        (["--robot", "toy_robot:not_a_robot"], "not a tmpc.robots.base.Robot"),
        (["--robot", "toy_robot:load", "--solver", "nosuch"], "solver(s) nosuch"),
        ([], "needs a robot"),
    ],
)
def test_cli_bad_inputs_give_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code, out = run_cli(capsys, *args, "--out", str(tmp_path / "d"), "--quiet")
    assert code == 2
    assert message in out and out.startswith("tmpc: error:")


def test_cli_out_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "file.txt"
    target.write_text("not a folder")
    code, out = run_cli(capsys, "--robot", "toy_robot:load", "--out", str(target), "--quiet")
    assert code == 2 and "is a file" in out
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    code, out = run_cli(
        capsys, "--robot", "toy_robot:load", "--out", str(tmp_path / "foreign"), "--quiet"
    )
    assert code == 2 and "holds no tmpc dataset" in out


def test_cli_missing_atlas_data_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("tmpc.robots.atlas")
    monkeypatch.setenv("TMPC_DATA_DIR", str(tmp_path / "nowhere"))
    code, out = run_cli(capsys, "--robot", "atlas", "--out", str(tmp_path / "d"), "--quiet")
    assert code == 2
    assert "nowhere" in out and "TMPC_DATA_DIR" in out
    assert not (tmp_path / "d").exists()  # nothing written before the robot is known
