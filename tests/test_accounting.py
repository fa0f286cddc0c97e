"""``tmpc bench accounting``: the sparse forms, the paper's accounting end to end, its report."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tmpc.robots
from tmpc.cli.main import main
from tmpc.errors import DataNotFoundError, InvalidProblemError
from tmpc.experiments import accounting
from tmpc.experiments.accounting import COLUMNS, accounting_table
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.outputs.report.ceiling import accounting_section, claims_above_ceiling
from tmpc.robots.sparse_form import sparse_form
from tmpc.solvers import solve

TINY = """
classifier: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
warm_start: {d_model: 8, n_heads: 2, n_layers: 1, d_feedforward: 16}
classifier_training: {batch_size: 64}
"""


def _robot(name: str) -> tmpc.robots.Robot:
    try:
        return tmpc.robots.load(name)
    except DataNotFoundError as error:  # Atlas without its reference data
        pytest.skip(str(error))


@pytest.mark.parametrize("name", ["upkie", "crazyflie", "atlas"])
def test_the_sparse_form_has_the_same_rows_and_the_same_optima(name: str) -> None:
    robot = _robot(name)
    form = sparse_form(robot)
    sparse, condensed = form.qp, robot.qp
    assert sparse.p == sparse.n - condensed.n > 0  # one equality per state variable
    assert sparse.rows.quantity == condensed.rows.quantity
    for key in ("stage", "side", "pair"):
        assert np.array_equal(getattr(sparse.rows, key), getattr(condensed.rows, key))
    actives = []
    for theta in robot.sample(6, seed=2):
        u = solve(condensed.instantiate(theta), "daqp")
        z = solve(sparse.instantiate(theta), "daqp")
        assert u.x is not None and z.x is not None and u.certificate and z.certificate
        scale = max(1.0, float(np.abs(z.x).max()))
        np.testing.assert_allclose(z.x[: condensed.n], u.x, atol=1e-6 * scale)
        np.testing.assert_allclose(form.lift(u.x, theta), z.x, atol=1e-6 * scale)
        # the same rows are active: a condensed active set is the sparse form's
        np.testing.assert_array_equal(z.certificate.active, u.certificate.active)
        actives.append(u.certificate.active.sum())
    assert max(actives) > 0  # the check saw active rows


def test_a_robot_without_dynamics_has_no_sparse_form() -> None:
    from toy_robot import load as toy

    with pytest.raises(InvalidProblemError, match="neither from a LinearMPC"):
        sparse_form(toy())


def test_a_sparse_form_of_other_dynamics_is_rejected() -> None:
    robot = tmpc.robots.load("upkie")
    mpc: LinearMPC = robot.mpc  # type: ignore[attr-defined]
    robot.mpc = dataclasses.replace(mpc, R=2.0 * mpc.R)  # type: ignore[attr-defined]
    with pytest.raises(InvalidProblemError, match="condensing the sparse form gives another QP"):
        sparse_form(robot)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny i.i.d. Upkie dataset and a tiny transformer with Π^w trained on it."""
    pytest.importorskip("torch")
    from tmpc.datasets.generate import generate
    from tmpc.datasets.spec import GenerationConfig

    root = tmp_path_factory.mktemp("accounting")
    config = GenerationConfig(n=200, chunk_size=100, fallback_solvers=())
    generate("upkie", root / "data" / "iid" / "upkie", config, quiet=True)
    (root / "tiny.yaml").write_text(TINY)
    status = main(
        ["train", "--robot", "upkie", "--data", str(root / "data" / "iid" / "upkie"),
         "--out", str(root / "models" / "iid" / "upkie"), "--results", str(root / "train"),
         "--config", str(root / "tiny.yaml"), "--epochs", "2", "--device", "cpu", "--quiet",
         "--model", "transformer,warmstart"]
    )  # fmt: skip
    assert status == 0
    return root


def _bench(root: Path, out: Path) -> int:
    return main(
        ["bench", "accounting", "--robots", "upkie", "--solvers", "daqp,piqp", "--protocols",
         "iid", "--data", str(root / "data"), "--models", str(root / "models"), "--out", str(out),
         "--n", "6", "--repeats", "2", "--warmup", "1", "--quiet"]
    )  # fmt: skip


def test_the_benchmark_runs_end_to_end_and_resumes(
    workspace: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = workspace / "results"
    assert _bench(workspace, out) == 0
    table = pd.read_csv(out / "accounting.csv")
    assert list(table.columns) == list(COLUMNS)
    assert set(zip(table["solver"], table["form"], strict=True)) == {
        (s, f) for s in ("daqp", "piqp") for f in ("condensed", "sparse")
    }
    assert table["available"].all() and (table["n"] == 6).all()
    sparse = table[table["form"] == "sparse"]
    assert (sparse["n_equalities"] == 200).all() and (sparse["n_variables"] == 250).all()
    assert (table["speedup_oracle"] > 0).all() and table["paper_speedup"].notna().all()
    assert (out / "accounting_run" / "run.json").exists()
    parts = pd.concat(pd.read_csv(p) for p in sorted((out / "accounting_parts").glob("*.csv")))
    oracle = parts[parts["method"].isin(["oracle", "oracle_cold"])]
    assert len(oracle) == 2 * 2 * 2 * 6 and oracle["certified"].all() and oracle["accepted"].all()
    # every answer certified; DAQP's (an exact active-set method) are the dataset's optimum in
    # both forms (lifted for the sparse form): the condensed and sparse optima agree
    assert parts["certified"].all()
    exact = parts[parts["solver"] == "daqp"]
    assert set(exact["form"]) == {"condensed", "sparse"} and (exact["dz"] < 1e-8).all()

    def measure(*args: object) -> None:
        raise AssertionError("a stored block was measured again")

    monkeypatch.setattr(accounting, "measure_block", measure)
    assert _bench(workspace, out) == 0  # every block read back from accounting_parts
    pd.testing.assert_frame_equal(pd.read_csv(out / "accounting.csv"), table)


def _block(robot: str, solver: str, times: dict[str, float]) -> pd.DataFrame:
    """Instance rows of one form with constant times (seconds) per method."""
    rows = [
        {"protocol": "closed_loop", "robot": robot, "solver": solver, "form": "condensed",
         "instance": i, "method": method, "time": seconds, "certified": True,
         "accepted": method != "full", "rows_kept": 2, "n_variables": 40, "n_equalities": 0,
         "n_inequalities": 8}
        for method, seconds in times.items() for i in range(3)
    ]  # fmt: skip
    return pd.DataFrame(rows)


def test_the_report_names_the_claims_above_the_oracle_ceiling(tmp_path: Path) -> None:
    times = {"full": 4e-3, "reduced": 3e-3, "oracle": 2e-3, "oracle_cold": 1e-3}
    crazyflie = accounting_table(_block("crazyflie", "highs", times), {"sparse": "no states"})
    fast = {**times, "oracle_cold": 1e-4}  # ceiling 40x, above the paper's 1.2x
    daqp = accounting_table(_block("crazyflie", "daqp", fast), {})
    table = pd.concat([crazyflie, daqp], ignore_index=True)
    row = table.iloc[0]
    assert row["speedup_ceiling"] == pytest.approx(4.0) and row["speedup_oracle"] == 2.0
    assert row["speedup_paper_formula"] == pytest.approx(4 / 3) and row["alpha"] == 1.0
    assert list(claims_above_ceiling(table)["solver"]) == ["highs"]  # 5.25x > 4x; daqp not
    table.to_csv(tmp_path / "accounting.csv", index=False)
    text = accounting_section(tmp_path)
    assert "| crazyflie | highs | 40 / 0 / 8 | 4 | 3 | 1 | 1.33× | 4.00× | 5.25× |" in text
    assert "not available: no states" in text
    assert "1 of the paper's 2 speedups exceed the oracle's ceiling: crazyflie/highs" in text
    assert "Not measured yet" in accounting_section(tmp_path / "none")
