"""The README's "Use tmpc on your own MPC problem" section, run as written.

Its shell commands (``tmpc data``, ``tmpc train``) and Python blocks run in order in a
temporary folder, with ``my_mpc.py`` written from the first block. The closed loops they
run (``StepController`` and ``TransformerMPC`` on the user's own robot, the certified step
on the Crazyflie) are then checked against the exact MPC's loop, with quadprog (an
independent solver) answering every step.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tmpc.config import REPO_ROOT

quadprog = pytest.importorskip("quadprog", reason="the independent reference needs quadprog")

SECTION = "## Use tmpc on your own MPC problem"
EXACT = 1e-6


def readme_section() -> str:
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index(SECTION)
    end = text.index("\n## ", start + len(SECTION))
    return text[start:end]


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", readme_section(), re.S)


def shell_commands() -> list[list[str]]:
    """The section's shell commands, continuation lines joined, comments dropped."""
    commands = []
    for block in blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(words)
    return commands


def exact_policy(robot: Any) -> Any:
    """θ ↦ quadprog's optimum of the robot's QP at θ."""

    def policy(theta: np.ndarray) -> np.ndarray:
        qp = robot.qp.instantiate(theta)
        return np.asarray(quadprog.solve_qp(qp.P, -qp.q, -qp.G.T, -qp.h, 0)[0], dtype=float)

    return policy


@pytest.fixture(scope="module")
def readme_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The namespace left by the section's Python blocks, after its shell commands."""
    folder = tmp_path_factory.mktemp("readme")
    python = blocks("python")
    (folder / "my_mpc.py").write_text(python[0], encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(folder), "MPLBACKEND": "Agg"}
    for words in shell_commands():
        assert words[0] == "tmpc", f"unexpected command in the README: {words}"
        command = [sys.executable, "-m", "tmpc.cli", *words[1:]]
        done = subprocess.run(
            command, cwd=folder, env=env, capture_output=True, text=True, timeout=900
        )
        assert done.returncode == 0, f"{shlex.join(words)} failed:\n{done.stderr[-3000:]}"
    namespace: dict[str, Any] = {"__name__": "readme"}
    old_cwd, old_path = Path.cwd(), list(sys.path)
    os.chdir(folder)
    sys.path.insert(0, str(folder))
    try:
        for number, code in enumerate(python[1:], start=2):
            exec(compile(code, f"README.md python block {number}", "exec"), namespace)
    finally:
        os.chdir(old_cwd)
        sys.path[:] = old_path
        sys.modules.pop("my_mpc", None)
    return namespace


@pytest.mark.slow
def test_the_section_lists_what_this_test_runs() -> None:
    assert [words[:2] for words in shell_commands()] == [["tmpc", "data"], ["tmpc", "train"]]
    assert len(blocks("python")) == 5


@pytest.mark.slow
def test_own_robot_loops_equal_the_exact_mpc(readme_run: dict[str, Any]) -> None:
    robot, x0 = readme_run["robot"], readme_run["x0"]
    exact = robot.simulate(x0, exact_policy(robot), steps=readme_run["loop"].inputs.shape[0])
    for name in ("loop", "loop_tmpc"):
        loop = readme_run[name]
        assert np.max(np.abs(loop.states - exact.states)) <= EXACT, name
        assert np.max(np.abs(loop.inputs - exact.inputs)) <= EXACT, name
    np.testing.assert_allclose(readme_run["state"], exact.states[-1], atol=EXACT)
    assert abs(exact.states[-1, 0]) < abs(x0[0])  # the loop regulates toward the origin
    assert readme_run["u0"].shape == (1,)
    assert readme_run["result"].certificate.optimal


@pytest.mark.slow
def test_crazyflie_loop_applies_absolute_motor_commands(readme_run: dict[str, Any]) -> None:
    drone, flight = readme_run["drone"], readme_run["flight"]
    reference = [0.5, 0.0, 0.5]
    exact = drone.simulate(flight.states[0], exact_policy(drone), 100, reference=reference)
    assert np.max(np.abs(flight.states - exact.states)) <= EXACT
    assert np.all((flight.inputs >= 0.0) & (flight.inputs <= 1.0))
    assert np.linalg.norm(flight.states[-1, :3] - reference) < 0.05  # it reached the target
