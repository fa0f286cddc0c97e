"""Bad inputs users reported: each raises a tmpc error that names the input and the fix.

One test (or parametrised case) per report: seeds and counts of the samplers,
tolerance profile names, non-numeric and complex data, QPs without variables,
θ that overflows q(θ) / h(θ), training devices, the NMPC sentence of the report,
and test collection without the reference data.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

import tmpc.robots
from tmpc.errors import (
    ConfigError,
    DataNotFoundError,
    InvalidParameterError,
    InvalidProblemError,
)
from tmpc.mpc.linear_mpc import LinearMPC
from tmpc.qp.certificate import PROFILES, Tolerances, certify, resolve_tolerances
from tmpc.qp.parametric import ParametricQP
from tmpc.qp.program import QP
from tmpc.robots.base import Robot
from tmpc.robots.linear import LinearRobot

REPO = Path(__file__).resolve().parents[1]


def _box_qp() -> QP:
    """min ½|x|² s.t. -1 <= x <= 1 in three variables."""
    return QP(np.eye(3), np.zeros(3), np.vstack([np.eye(3), -np.eye(3)]), np.ones(6))


def _family() -> ParametricQP:
    """Two variables, θ in R³: q = 10 θ_{0,1}, h = 1 + 10 [I; -I] θ_{0,1}, b = 10 θ_2."""
    G = np.vstack([np.eye(2), -np.eye(2)])
    maps = 10.0 * np.eye(2, 3)
    return ParametricQP(
        np.eye(2), G, np.zeros(2), maps, np.ones(4), G @ maps,
        A=np.ones((1, 2)), b0=np.zeros(1), b_theta=np.array([[0.0, 0.0, 10.0]]), name="toy",
    )  # fmt: skip


def _double_integrator() -> LinearRobot:
    mpc = LinearMPC(
        np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]]),
        Q=np.eye(2), R=np.eye(1), horizon=5, input_lower=[-1.0], input_upper=[1.0],
    )  # fmt: skip
    return LinearRobot("double_integrator", mpc, 0.1, [-1.0, -1.0], [1.0, 1.0])


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    """The paper's robots (those whose reference data is there) and a LinearRobot."""
    loaded: dict[str, Robot] = {"linear": _double_integrator()}
    for name in tmpc.robots.ROBOTS:
        with contextlib.suppress(DataNotFoundError):  # its tests skip below
            loaded[name] = tmpc.robots.load(name)
    return loaded


def _robot(robots: dict[str, Robot], name: str) -> Robot:
    if name not in robots:
        pytest.skip(f"the reference data of {name} is missing")
    return robots[name]


# --- 1. sampler seeds and counts ----------------------------------------------------------------

ROBOT_NAMES = (*tmpc.robots.ROBOTS, "linear")


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("method", ["sample", "initial_states"])
@pytest.mark.parametrize(
    ("seed", "shown"),
    [(-1, "int -1"), ("a", "str 'a'"), (True, "bool True"), (1.5, "float 1.5"),
     (None, "NoneType None")],
)  # fmt: skip
def test_bad_seed_is_named(
    robots: dict[str, Robot], name: str, method: str, seed: Any, shown: str
) -> None:
    draw = getattr(_robot(robots, name), method)
    with pytest.raises(InvalidParameterError, match=rf"seed must be an integer >= 0, got {shown}"):
        draw(2, seed=seed)


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("n", [0, -3, 2.0, True, "2"])
def test_bad_count_is_named(robots: dict[str, Robot], name: str, n: Any) -> None:
    with pytest.raises(InvalidParameterError, match=rf"n must be a positive integer, got {n!r}"):
        _robot(robots, name).sample(n, seed=0)


def test_valid_seeds_still_sample(robots: dict[str, Robot]) -> None:
    robot = robots["linear"]
    np.testing.assert_array_equal(robot.sample(3, seed=np.int64(7)), robot.sample(3, seed=7))
    with pytest.raises(InvalidParameterError, match="episode_steps must be a positive integer"):
        robot.sample_closed_loop(4, 0, lambda theta: np.zeros(robot.qp.n), episode_steps=0)


# --- 2. tolerance profile names -----------------------------------------------------------------


def test_unknown_tolerance_profile_names_the_profiles() -> None:
    qp = _box_qp()
    with pytest.raises(ConfigError, match=r"unknown tolerance profile 'bogus'.*'high', 'default'"):
        certify(qp, np.zeros(3), np.zeros(6), tol="bogus")
    with pytest.raises(ConfigError, match=r"got int 3"):
        resolve_tolerances(3)  # type: ignore[arg-type]
    assert resolve_tolerances("low") is PROFILES["low"]
    custom = Tolerances(primal=1e-3)
    assert resolve_tolerances(custom) is custom


# --- 3. non-numeric candidates ------------------------------------------------------------------


@pytest.mark.parametrize("name", ["x", "y", "y_eq"])
def test_non_numeric_candidate_is_named(name: str) -> None:
    qp = QP(np.eye(3), np.zeros(3), np.eye(3), np.ones(3), np.ones((1, 3)), np.zeros(1))
    values: dict[str, Any] = {"x": np.zeros(3), "y": np.zeros(3), "y_eq": np.zeros(1)}
    values[name] = ["a"] * len(values[name])
    with pytest.raises(
        InvalidProblemError, match=rf"{name} is not a numeric array.*must hold real"
    ):
        certify(qp, values["x"], values["y"], y_eq=values["y_eq"])


# --- 4. complex data ----------------------------------------------------------------------------

COMPLEX = 1.0 + 1e-3j


def _complex_qp(field: str) -> Callable[[], object]:
    data: dict[str, Any] = {"P": np.eye(2), "q": np.zeros(2), "G": np.eye(2), "h": np.ones(2),
                            "A": np.ones((1, 2)), "b": np.ones(1)}  # fmt: skip
    data[field] = data[field] * COMPLEX
    return lambda: QP(**data)


def _complex_family(field: str) -> Callable[[], object]:
    G = np.vstack([np.eye(2), -np.eye(2)])
    data: dict[str, Any] = {"P": np.eye(2), "G": G, "q0": np.zeros(2), "q_theta": np.eye(2),
                            "h0": np.ones(4), "h_theta": G.copy(), "A": np.ones((1, 2)),
                            "b0": np.zeros(1), "b_theta": np.ones((1, 2))}  # fmt: skip
    data[field] = data[field] * COMPLEX
    return lambda: ParametricQP(**data)


@pytest.mark.filterwarnings("error")  # no ComplexWarning: the input is refused, not truncated
@pytest.mark.parametrize(
    ("build", "name"),
    [pytest.param(_complex_qp(f), f, id=f"QP-{f}") for f in ("P", "q", "G", "h", "A", "b")]
    + [pytest.param(_complex_family(f), f, id=f"ParametricQP-{f}")
       for f in ("P", "G", "q0", "q_theta", "h0", "h_theta", "A", "b0", "b_theta")]
    + [pytest.param(lambda: _family().check_theta(np.array([1.0, 2.0j, 0.0])), "θ",
                    id="check_theta"),
       pytest.param(lambda: _family().instantiate([COMPLEX, 0.0, 0.0]), "θ", id="instantiate"),
       pytest.param(lambda: _family().instantiate_batch(np.ones((2, 3)) * COMPLEX), "θ",
                    id="instantiate_batch"),
       pytest.param(lambda: certify(_box_qp(), np.zeros(3) * COMPLEX), "x", id="certify-x"),
       pytest.param(lambda: certify(_box_qp(), np.zeros(3), np.zeros(6) * COMPLEX), "y",
                    id="certify-y")],
)  # fmt: skip
def test_complex_input_is_rejected(build: Callable[[], object], name: str) -> None:
    error = InvalidParameterError if name == "θ" else InvalidProblemError
    with pytest.raises(error, match=rf"^{name} is complex \(complex128\); tmpc's QPs are real"):
        build()


# --- 5. QPs without decision variables ----------------------------------------------------------


def test_qp_without_variables_is_rejected() -> None:
    with pytest.raises(InvalidProblemError, match=r"the QP has no decision variables \(n = 0\)"):
        QP(np.zeros((0, 0)), np.zeros(0), None, None)  # type: ignore[arg-type]
    with pytest.raises(InvalidProblemError, match=r"ParametricQP has no decision variables"):
        ParametricQP(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0), np.zeros((0, 1)),
                     np.zeros(0), np.zeros((0, 1)))  # fmt: skip


# --- 6. θ whose q(θ), h(θ), b(θ) overflow -------------------------------------------------------


@pytest.mark.filterwarnings("error")  # no RuntimeWarning from NumPy before the tmpc error
def test_overflowing_theta_is_blamed() -> None:
    family = _family()
    with pytest.raises(
        InvalidParameterError,
        match=r"θ is finite but too large \(max \|θ\| = 1e\+308\): q\(θ\) and h\(θ\) overflow "
        r"to inf/NaN in float64; toy expects θ",
    ):
        family.instantiate(np.array([1e308, -1e308, 0.0]))
    with pytest.raises(
        InvalidParameterError, match=r": b\(θ\) overflows .*\(first in batch row 1\)"
    ):
        family.instantiate_batch(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1e308]]))
    with pytest.raises(InvalidParameterError, match=r"max \|θ\| = 1e\+308"):
        family.linear_terms(np.array([0.0, 1e308, 0.0]))
    # Large but representable: the checked path returns what the affine map gives.
    np.testing.assert_array_equal(family.instantiate([1e307, 0.0, 0.0]).q, [1e308, 0.0])
    np.testing.assert_array_equal(family.instantiate([1.0, 2.0, 3.0]).q, [10.0, 20.0])


def test_overflowing_theta_of_a_robot(robots: dict[str, Robot]) -> None:
    robot = _robot(robots, "upkie")
    theta = np.full(robot.n_params, 1e308)
    with pytest.raises(InvalidParameterError, match=r"max \|θ\| = 1e\+308.*upkie"):
        robot.qp.instantiate(theta)


# --- 7. training devices ------------------------------------------------------------------------


def test_bad_training_device_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    torch = pytest.importorskip("torch")
    from tmpc.learn.training.fitting import resolve_device

    with pytest.raises(ConfigError, match=r"--device 'bogus' is not a device.*\"cuda:N\""):
        resolve_device("bogus")
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"--device cuda:0: no CUDA device here"):
        resolve_device("cuda:0")
    assert resolve_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ConfigError, match=r"--device cuda:3: this machine has 1 CUDA device "):
        resolve_device("cuda:3")


# --- 8. the NMPC sentence of the report ---------------------------------------------------------


@pytest.mark.parametrize("infeasible", [0, 1])
def test_nmpc_feasibility_sentence_follows_the_csv(tmp_path: Path, infeasible: int) -> None:
    from results_fixtures import write_results

    from tmpc.outputs.report.context import ReportContext
    from tmpc.outputs.report.performance import nmpc_section
    from tmpc.outputs.schemas import Inputs

    results = write_results(tmp_path / "results")
    frame = pd.read_csv(results / "nmpc.csv")
    at_k = frame.index[
        (frame["obstacles"] == frame["obstacles"].max()) & (frame["method"] == "learned")
    ]
    frame.loc[at_k[:infeasible], "feasible"] = False
    frame.to_csv(results / "nmpc.csv", index=False)
    ctx = ReportContext(Inputs(results, tmp_path / "data"), tmp_path / "figures", tmp_path / "r.md")
    text = "\n".join(nmpc_section(ctx))
    learned, merged = text.split("Merging by log-sum-exp")
    if infeasible:
        assert f"with 1 of {len(at_k)} answers **not feasible** for all K obstacles" in learned
        assert "every answer feasible" not in learned
        assert "with every answer feasible for all K obstacles" in merged  # those were untouched
    else:
        assert "with every answer feasible for all K obstacles" in text


# --- 9. collecting the kernel tests without the reference data ----------------------------------


def test_kernel_tests_skip_without_reference_data(tmp_path: Path) -> None:
    from tmpc.qp.kernels import AVAILABLE

    env = {**os.environ, "TMPC_DATA_DIR": str(tmp_path)}  # an empty reference-data folder
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
         str(REPO / "tests" / "test_kernels.py")],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    output = run.stdout + run.stderr
    assert run.returncode == 0, output  # a collection error exits with 2
    summary = output.strip().splitlines()[-1]
    assert "error" not in summary and "skipped" in summary, output
    if AVAILABLE:  # else the whole module skips for the missing kernels
        assert "reference data for qpbenchmark is missing" in output, output


def test_transformer_mpc_load_names_an_unknown_setting(tmp_path) -> None:
    from tmpc.control.loop import TransformerMPC
    from tmpc.errors import ConfigError

    with pytest.raises(ConfigError, match=r"unknown field\(s\) foo; known fields: solver"):
        TransformerMPC.load(tmp_path, foo=1)
    with pytest.raises(ConfigError, match="polish must be true or false"):
        TransformerMPC.load(tmp_path, polish="yes")
