"""``tmpc bench closedloop``: the robots in closed loop, full MPC vs TransformerMPC.

From the same initial states (``robot.initial_states``), each robot is
simulated on its own dynamics (nonlinear where it has them) twice: with the
full QP solved by the backend, and with :class:`~tmpc.control.loop.TransformerMPC`
on the same backend. Because every TransformerMPC answer is certified optimal
for the original QP, the two trajectories must agree to solver tolerance (the
paper's "no loss in performance"); the per-step controller time of both is
recorded. Writes ``closed_loop.csv`` (tidy: one row per robot, episode,
controller, step) and prints the largest trajectory difference per robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from tmpc.errors import ConfigError
from tmpc.experiments.bench_settings import RobotBenchSettings
from tmpc.experiments.clock import single_thread
from tmpc.provenance import write_run_info

__all__ = ["ClosedLoopSettings", "run", "run_closed_loop", "trajectory_gaps"]


@dataclass(frozen=True)
class ClosedLoopSettings(RobotBenchSettings):
    """Settings of ``tmpc bench closedloop``.

    Attributes
    ----------
    solver:
        Backend of both controllers (the full QP and TransformerMPC's).
    episodes:
        Initial states per robot, > 0.
    steps:
        MPC steps per episode (sampling periods), > 0.
    seed:
        Seed of the initial states (``robot.initial_states``).
    """

    solver: str = "daqp"
    episodes: int = 3
    steps: int = 100
    seed: int = 7

    def __post_init__(self) -> None:
        if self.episodes <= 0 or self.steps <= 0:
            raise ConfigError("episodes and steps must be positive")


def _episode_frame(
    robot: str, episode: int, controller: str, loop: Any, paths: list[str]
) -> pd.DataFrame:
    steps = loop.inputs.shape[0]
    frame = pd.DataFrame(
        {
            "robot": robot,
            "episode": episode,
            "controller": controller,
            "step": np.arange(steps),
            "time": loop.times[:steps],
            "solve_time": loop.solve_times,
            "path": paths if paths else ["full"] * steps,
        }
    )
    for j in range(loop.states.shape[1]):
        frame[f"state_{j}"] = loop.states[:steps, j]
    for j in range(loop.inputs.shape[1]):
        frame[f"input_{j}"] = loop.inputs[:, j]
    return frame


def _robot_frames(name: str, config: ClosedLoopSettings) -> list[pd.DataFrame]:
    """Both controllers from the same initial states of one robot."""
    from tmpc.control.loop import TransformerMPC
    from tmpc.solvers import solve

    pipeline = TransformerMPC.load(config.model_dir / name, solver=config.solver)
    robot = pipeline.robot
    paths: list[str] = []

    def accelerated(theta: np.ndarray) -> np.ndarray:
        result = pipeline.solve(theta)
        paths.append(result.path)
        return result.x

    def full(theta: np.ndarray) -> np.ndarray:
        solution = solve(robot.qp.instantiate(theta), config.solver)
        assert solution.x is not None
        return solution.x

    frames = []
    for episode, x0 in enumerate(robot.initial_states(config.episodes, config.seed)):
        paths.clear()
        reference = robot.simulate(x0, full, config.steps)
        loop = robot.simulate(x0, accelerated, config.steps)
        frames.append(_episode_frame(name, episode, "full", reference, []))
        frames.append(_episode_frame(name, episode, "tmpc", loop, list(paths)))
    return frames


def run_closed_loop(config: ClosedLoopSettings) -> pd.DataFrame:
    """Simulate every robot with both controllers; write ``closed_loop.csv`` into ``config.out``."""
    with single_thread():
        frames = [frame for name in config.robots for frame in _robot_frames(name, config)]
    frame = pd.concat(frames, ignore_index=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "closed_loop.csv", index=False)
    write_run_info(out / "closed_loop_run", config)
    return frame


def trajectory_gaps(frame: pd.DataFrame) -> pd.DataFrame:
    """Largest |state difference| between the two controllers, per robot and episode."""
    state_columns = [c for c in frame.columns if c.startswith("state_")]
    rows = []
    for (robot, episode), block in frame.groupby(["robot", "episode"]):
        full = block[block.controller == "full"].sort_values("step")
        tmpc = block[block.controller == "tmpc"].sort_values("step")
        columns = [c for c in state_columns if full[c].notna().any()]
        gap = np.nanmax(np.abs(full[columns].to_numpy() - tmpc[columns].to_numpy()))
        rows.append(
            {
                "robot": robot,
                "episode": episode,
                "max_state_gap": float(gap),
                "mean_time_full": full.solve_time.mean(),
                "mean_time_tmpc": tmpc.solve_time.mean(),
                "fraction_reduced": float((tmpc.path == "reduced").mean()),
            }
        )
    return pd.DataFrame(rows)


def run(settings: ClosedLoopSettings) -> int:
    """Entry point of ``tmpc bench closedloop``."""
    frame = run_closed_loop(settings)
    print(trajectory_gaps(frame).to_string(index=False))
    return 0
