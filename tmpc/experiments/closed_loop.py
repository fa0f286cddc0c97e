"""``tmpc bench closedloop``: the robots in closed loop, full MPC vs TransformerMPC.

From the same initial states (``robot.initial_states``), each robot is
simulated on its own dynamics (nonlinear where it has them) twice: with the
full QP solved by the backend, and with :class:`~tmpc.control.loop.TransformerMPC`
on the same backend. Because every TransformerMPC answer is certified optimal
for the original QP, the two trajectories must agree to solver tolerance (the
paper's "no loss in performance"); the per-step controller time of both is
recorded. Writes ``closed_loop.csv`` (tidy: one row per robot, episode,
controller, step) and prints the largest trajectory difference per robot.

Besides the state and input columns (``state_<j>``, ``input_<j>``: the
simulator's state at the start of the step and the input applied), each row has
``rows`` (inequality rows of the robot's QP), ``active_rows`` (rows active at
the controller's certified answer), ``rows_predicted`` and ``rows_kept`` (rows
the predictor kept and rows of the QP that answered; ``rows`` for the full
MPC). ``closed_loop_signals.csv`` names each ``state_<j>`` / ``input_<j>``
column of each robot with its physical name, unit and MPC bounds
(:meth:`~tmpc.robots.base.Robot.state_signals`, :meth:`~tmpc.robots.base.Robot.input_signals`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from tmpc.errors import ConfigError
from tmpc.experiments.bench_settings import RobotBenchSettings
from tmpc.experiments.clock import single_thread
from tmpc.provenance import write_run_info
from tmpc.solvers import solver_name

__all__ = [
    "SIGNAL_COLUMNS",
    "ClosedLoopSettings",
    "run",
    "run_closed_loop",
    "signal_table",
    "trajectory_gaps",
]

#: Columns of ``closed_loop_signals.csv``: one row per robot and state/input column.
SIGNAL_COLUMNS = ("robot", "column", "name", "unit", "lower", "upper")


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
        object.__setattr__(self, "solver", solver_name(self.solver))


@dataclass
class _Answers:
    """What one controller answered at each step of an episode (filled as it runs).

    The certificates are kept and their active rows counted after the episode,
    outside the timed controller call.
    """

    rows: int
    certificates: list[Any] = field(default_factory=list)
    predicted: list[Any] = field(default_factory=list)
    kept: list[Any] = field(default_factory=list)
    paths: list[str] = field(default_factory=list)

    def add(self, certificate: Any, predicted: Any, kept: Any, path: str) -> None:
        """One step: its answer's certificate, rows predicted and kept (masks), and path."""
        self.certificates.append(certificate)
        self.predicted.append(predicted)
        self.kept.append(kept)
        self.paths.append(path)

    def active(self) -> list[int]:
        """Rows active at each step's certified answer."""
        return [int(np.count_nonzero(c.active)) for c in self.certificates]

    @staticmethod
    def counts(masks: list[Any]) -> list[int]:
        """Rows in each step's mask."""
        return [int(np.count_nonzero(mask)) for mask in masks]


def _episode_frame(
    robot: str, episode: int, controller: str, loop: Any, answers: _Answers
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
            "path": answers.paths,
            "rows": answers.rows,
            "active_rows": answers.active(),
            "rows_predicted": answers.counts(answers.predicted),
            "rows_kept": answers.counts(answers.kept),
        }
    )
    for j in range(loop.states.shape[1]):
        frame[f"state_{j}"] = loop.states[:steps, j]
    for j in range(loop.inputs.shape[1]):
        frame[f"input_{j}"] = loop.inputs[:, j]
    return frame


def signal_table(name: str, robot: Any) -> pd.DataFrame:
    """``closed_loop_signals.csv`` rows of one robot (:data:`SIGNAL_COLUMNS`)."""
    rows = [
        (name, f"{kind}_{j}", signal.name, signal.unit, signal.lower, signal.upper)
        for kind, signals in (("state", robot.state_signals()), ("input", robot.input_signals()))
        for j, signal in enumerate(signals)
    ]
    return pd.DataFrame(rows, columns=list(SIGNAL_COLUMNS))


def _robot_frames(name: str, config: ClosedLoopSettings) -> tuple[list[pd.DataFrame], Any]:
    """Both controllers from the same initial states of one robot, and the robot."""
    from tmpc.control.loop import TransformerMPC
    from tmpc.solvers import solve

    pipeline = TransformerMPC.load(config.model_dir / name, solver=config.solver)
    robot = pipeline.robot
    m = int(robot.qp.G.shape[0])
    everything = np.ones(m, dtype=bool)
    answers: dict[str, _Answers] = {}

    def accelerated(theta: np.ndarray) -> np.ndarray:
        result = pipeline.solve(theta)
        answers["tmpc"].add(result.certificate, result.predicted, result.kept, result.path)
        return result.x

    def full(theta: np.ndarray) -> np.ndarray:
        solution = solve(robot.qp.instantiate(theta), config.solver)
        assert solution.x is not None
        answers["full"].add(solution.certificate, everything, everything, "full")
        return solution.x

    frames = []
    for episode, x0 in enumerate(robot.initial_states(config.episodes, config.seed)):
        answers = {"full": _Answers(m), "tmpc": _Answers(m)}
        reference = robot.simulate(x0, full, config.steps)
        loop = robot.simulate(x0, accelerated, config.steps)
        frames.append(_episode_frame(name, episode, "full", reference, answers["full"]))
        frames.append(_episode_frame(name, episode, "tmpc", loop, answers["tmpc"]))
    return frames, robot


def run_closed_loop(config: ClosedLoopSettings) -> pd.DataFrame:
    """Simulate every robot with both controllers; write ``closed_loop.csv`` and
    ``closed_loop_signals.csv`` into ``config.out``."""
    frames, signals = [], []
    with single_thread():
        for name in config.robots:
            episodes, robot = _robot_frames(name, config)
            frames += episodes
            signals.append(signal_table(name, robot))
    frame = pd.concat(frames, ignore_index=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "closed_loop.csv", index=False)
    pd.concat(signals, ignore_index=True).to_csv(out / "closed_loop_signals.csv", index=False)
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
