"""The unit of work of :mod:`tmpc.datasets.generate`: sample, solve and certify one chunk.

A :class:`ChunkTask` names the instances ``first .. first + count - 1`` of a
dataset and carries only configs (the robot's :class:`~tmpc.datasets.generate.RobotSpec`
and the :class:`~tmpc.datasets.generate.GenerationConfig`), so that any worker — this
process, a local process pool, a remote Dask worker — rebuilds the robot and
computes the same :class:`ChunkResult` with :func:`solve_chunk`.

Chunk ``k`` samples with its own seed :func:`chunk_seed` ``(seed, k)``; BLAS
runs on one thread, so every floating-point result is the same whichever
worker computes it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from tmpc.errors import InvalidParameterError
from tmpc.qp.polish import polish
from tmpc.qp.program import QP
from tmpc.robots.base import Robot

if TYPE_CHECKING:
    from tmpc.datasets.spec import GenerationConfig, RobotSpec
    from tmpc.qp.certificate import Certificate
    from tmpc.qp.solution import Solution

__all__ = [
    "ChunkResult",
    "ChunkTask",
    "cached_robot",
    "certified_solve",
    "chunk_seed",
    "plan_chunks",
    "solve_chunk",
]

_ROBOTS: dict[str, Robot] = {}


def cached_robot(spec: RobotSpec) -> Robot:
    """The robot of ``spec``, built once per process (workers reuse it across chunks)."""
    robot = _ROBOTS.get(spec.key)
    if robot is None:
        robot = _ROBOTS[spec.key] = spec.build()
    return robot


def chunk_seed(seed: int, chunk: int) -> int:
    """The sampling seed of chunk ``chunk``: ``SeedSequence(seed, spawn_key=(chunk,))``.

    The ``chunk``-th child of ``numpy.random.SeedSequence(seed).spawn``, as a
    32-bit integer (what every ``sample(n, seed)`` accepts).
    """
    sequence = np.random.SeedSequence(seed, spawn_key=(chunk,))
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class ChunkTask:
    """One unit of work: the instances ``first .. first + count - 1``.

    Attributes
    ----------
    robot: the robot to rebuild.
    config: the generation config.
    chunk: chunk number ``k`` (seeds the sampling).
    first: index of the chunk's first instance.
    count: number of instances (``chunk_size``, fewer for the last chunk).
    """

    robot: RobotSpec
    config: GenerationConfig
    chunk: int
    first: int
    count: int


@dataclass
class ChunkResult:
    """What a worker sends back for one :class:`ChunkTask`.

    Attributes
    ----------
    task: the task.
    arrays: the chunk arrays (:data:`tmpc.datasets.store.ARRAYS` and ``EXTRA_ARRAYS``).
    failures: one record per instance no solver certified (index, θ, attempts).
    solve_time: seconds (setup + solve) of the certifying solver, per stored instance.
    lost: closed loop: episode steps never reached because an earlier step failed.
    seconds: wall-clock seconds the worker spent on the chunk.
    """

    task: ChunkTask
    arrays: dict[str, NDArray[Any]]
    failures: list[dict[str, Any]]
    solve_time: list[float]
    lost: int
    seconds: float

    def log(self) -> dict[str, Any]:
        """The chunk log written beside the ``.npz`` (plain data)."""
        return {
            "chunk": self.task.chunk,
            "first": self.task.first,
            "count": self.task.count,
            "stored": len(self.solve_time),
            "failures": self.failures,
            "lost": self.lost,
            "solve_time": self.solve_time,
            "solvers": self.arrays["solver"].tolist(),
            "seconds": self.seconds,
        }


def plan_chunks(robot: RobotSpec, config: GenerationConfig) -> list[ChunkTask]:
    """All chunks of a dataset, in order."""
    size = config.chunk_size
    return [
        ChunkTask(robot, config, k, first, min(size, config.n - first))
        for k, first in enumerate(range(0, config.n, size))
    ]


@dataclass
class _Record:
    """One certified instance."""

    index: int
    theta: NDArray[np.float64]
    solution: Solution
    certificate: Certificate  # the solution's certificate (optimal)
    attempts: int  # solvers tried, the certifying one included
    polished: bool  # True when :func:`polish` replaced the solver's answer

    @classmethod
    def of(
        cls,
        index: int,
        theta: NDArray[np.float64],
        solution: Solution,
        attempts: int,
        polished: bool,
    ) -> _Record:
        """The record of a certified ``solution``."""
        assert solution.certificate is not None and solution.x is not None
        theta = np.array(theta, dtype=float)
        return cls(index, theta, solution, solution.certificate, attempts, polished)


def certified_solve(
    qp: QP, solvers: tuple[str, ...], tolerances: str
) -> tuple[Solution | None, list[dict[str, Any]], bool]:
    """Solve ``qp`` with the first of ``solvers`` whose answer certifies.

    Returns the certified :class:`tmpc.solvers.Solution` (``None`` when no
    solver certifies; :func:`polish` applied), one record per failed attempt
    (solver, status, why), and whether the answer was polished.
    """
    from tmpc.solvers import solve

    failed: list[dict[str, Any]] = []
    for name in solvers:
        solution = solve(qp, name, tolerances=tolerances, check=False)
        if solution.optimal and solution.certificate is not None:
            polished = polish(qp, solution)
            return polished or solution, failed, polished is not None
        reasons = solution.certificate.failures() if solution.certificate is not None else []
        failed.append(
            {
                "solver": name,
                "status": solution.status,
                "raw_status": str(solution.raw_status),
                "reasons": reasons,
            }
        )
    return None, failed, False


def _sample_random(robot: Robot, task: ChunkTask) -> Iterator[tuple[int, NDArray[np.float64]]]:
    thetas = robot.qp.check_theta(
        robot.sample(task.count, chunk_seed(task.config.seed, task.chunk))
    )
    if thetas.shape != (task.count, robot.n_params):
        raise InvalidParameterError(
            f"{robot.name}.sample({task.count}, seed) returned shape {thetas.shape}, "
            f"expected ({task.count}, {robot.n_params})"
        )
    for offset, theta in enumerate(thetas):
        yield task.first + offset, theta


class _StepFailedError(Exception):
    """Raised inside a closed-loop controller when no solver certifies a step."""


def _run_random(robot: Robot, task: ChunkTask, failures: list[dict[str, Any]]) -> list[_Record]:
    records = []
    solvers, tol = task.config.solvers, task.config.tolerances
    for index, theta in _sample_random(robot, task):
        solution, failed, polished = certified_solve(robot.qp.instantiate(theta), solvers, tol)
        if solution is None:
            failures.append({"index": index, "theta": theta.tolist(), "attempts": failed})
        else:
            records.append(_Record.of(index, theta, solution, len(failed) + 1, polished))
    return records


def _run_closed_loop(
    robot: Robot, task: ChunkTask, failures: list[dict[str, Any]]
) -> tuple[list[_Record], int]:
    """Episodes of the MPC itself; every visited θ is an instance. Returns (records, lost)."""
    steps, solvers, tol = task.config.episode_steps, task.config.solvers, task.config.tolerances
    episodes = -(-task.count // steps)
    starts = robot.initial_states(episodes, chunk_seed(task.config.seed, task.chunk))
    records: list[_Record] = []
    lost = 0
    for episode in range(episodes):
        length = min(steps, task.count - episode * steps)
        first = task.first + episode * steps
        done: list[_Record] = []

        def controller(theta: NDArray[np.float64], first: int = first, done: list = done) -> Any:
            index = first + len(done)
            solution, failed, polished = certified_solve(robot.qp.instantiate(theta), solvers, tol)
            if solution is None:
                failures.append({"index": index, "theta": theta.tolist(), "attempts": failed})
                raise _StepFailedError
            done.append(_Record.of(index, theta, solution, len(failed) + 1, polished))
            return solution.x

        try:
            robot.simulate(starts[episode], controller, length)
        except _StepFailedError:
            lost += length - len(done) - 1
        except InvalidParameterError as error:  # the simulated state diverged
            failures.append(
                {"index": first + len(done), "theta": None, "attempts": [{"reason": str(error)}]}
            )
            lost += length - len(done) - 1
        records.extend(done)
    return records, lost


def _pack(robot: Robot, records: list[_Record]) -> dict[str, NDArray[Any]]:
    """The chunk arrays (:data:`ARRAYS` then :data:`EXTRA_ARRAYS`), with empty-safe shapes."""
    d, n, m = robot.n_params, robot.qp.n, robot.qp.m
    certificates = [r.certificate for r in records]

    def stack(values: list[Any], shape: tuple[int, ...], dtype: Any) -> NDArray[Any]:
        return np.array(values, dtype=dtype).reshape((len(records), *shape))

    return {
        "index": stack([r.index for r in records], (), np.int64),
        "theta": stack([r.theta for r in records], (d,), np.float64),
        "active": stack([c.active for c in certificates], (m,), bool),
        "strongly_active": stack([c.strongly_active for c in certificates], (m,), bool),
        "z": stack([r.solution.x for r in records], (n,), np.float64),
        "y": stack([c.y for c in certificates], (m,), np.float64),
        "objective": stack([c.objective for c in certificates], (), np.float64),
        "solver": np.array([r.solution.solver for r in records], dtype=np.str_),
        "primal_residual": stack([c.primal_residual for c in certificates], (), np.float64),
        "dual_residual": stack([c.dual_residual for c in certificates], (), np.float64),
        "duality_gap": stack([c.duality_gap for c in certificates], (), np.float64),
        "dual_sign": stack([c.dual_sign for c in certificates], (), np.float64),
        "complementarity": stack([c.complementarity for c in certificates], (), np.float64),
        "iterations": stack([r.solution.iterations for r in records], (), np.int64),
        "attempts": stack([r.attempts for r in records], (), np.int64),
        "polished": stack([r.polished for r in records], (), bool),
    }


def solve_chunk(task: ChunkTask) -> ChunkResult:
    """Sample, solve and certify one chunk (runs on a worker; BLAS pinned to 1 thread).

    One BLAS thread everywhere makes every floating-point result the same
    whichever worker runs the chunk.
    """
    from threadpoolctl import threadpool_limits

    start = time.perf_counter()
    robot = cached_robot(task.robot)
    failures: list[dict[str, Any]] = []
    with threadpool_limits(limits=1):
        if task.config.sampler == "random":
            records, lost = _run_random(robot, task, failures), 0
        else:
            records, lost = _run_closed_loop(robot, task, failures)
    records.sort(key=lambda r: r.index)
    return ChunkResult(
        task=task,
        arrays=_pack(robot, records),
        failures=failures,
        solve_time=[float(r.solution.total_time) for r in records],
        lost=lost,
        seconds=time.perf_counter() - start,
    )
