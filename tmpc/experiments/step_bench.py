"""``tmpc bench step``: the cost of one certified MPC step, tmpc against a practitioner's loop.

For each robot and stream (:mod:`tmpc.experiments.streams`: ``closed_loop``,
``iid``, ``closed_loop_switch``), every method answers every θ of the stream with
the call a user makes, batch 1, BLAS and PyTorch on one thread, timed as wall time
around that call (``time.perf_counter_ns``), methods interleaved round-robin with
``repeats`` separate passes over the stream (:func:`~tmpc.experiments.clock.round_robin`):
no method sees one θ twice in a row, and a method with state (a hot workspace, the
previous step's working set) starts each call from the previous instance of the
stream. Every answer is then checked, untimed, against the stream's exact optimum.

Methods (:data:`METHODS`; the baselines are in :mod:`tmpc.experiments.lean_baselines`):

``daqp_lean_hot``, ``daqp_lean_cold``, ``daqp_hot``, ``qpoases_hot``
    the plain full QP (see :mod:`~tmpc.experiments.lean_baselines`).
``tinympc``
    TinyMPC on the Crazyflie (only there, and only when ``import tinympc`` works);
    not certified.
``tmpc_step``
    :class:`tmpc.control.step.StepController` from the stream's model folder
    (``<model_dir>/<protocol>/<robot>``): the previous step's shifted working set,
    then the transformer's, each certified before it is used, then the dual active-set
    method warm-started from them (DAQP only for numerical trouble).
``tmpc_step_transformer_only``
    the same without the previous-step candidate (``use_previous=False``).

``results/step.csv`` has one row per robot × protocol × segment × method
(:data:`COLUMNS`): the median, p99 and mean over all timed calls (``n × repeats``),
the fraction of certified answers, the largest ``|z − z*| / max(1, |z*|)``, and for
tmpc the share answered by each candidate (``share_<candidate>``), and the median
and largest iterations (DAQP's; tmpc's active-set iterations, 0 when a candidate
set was right). Segments, each with every method's row on the same steps: ``all``
(the whole stream); ``hard`` (the steps whose optimal active set is not the previous
step's shifted by one stage, :meth:`~tmpc.experiments.streams.Stream.hard`);
``start`` (the first step of each episode, on closed-loop streams); on switch streams
``switch`` (the first step after each reference change) and ``track``.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tmpc.errors import ConfigError, TmpcError
from tmpc.experiments.bench_settings import RobotBenchSettings
from tmpc.experiments.clock import Timed, round_robin, single_thread
from tmpc.experiments.lean_baselines import Checked
from tmpc.experiments.step_table import (
    CANDIDATES,
    COLUMNS,
    FLAG_SEGMENTS,
    format_step_table,
    summarise,
)
from tmpc.experiments.streams import STREAMS, Stream

__all__ = [
    "CANDIDATES",
    "COLUMNS",
    "METHODS",
    "Method",
    "StepSettings",
    "run",
    "run_step",
    "summarise",
]

#: Methods, in the order of the result rows.
METHODS = (
    "daqp_lean_hot", "daqp_lean_cold", "daqp_hot", "qpoases_hot", "tinympc", "tmpc_step",
    "tmpc_step_transformer_only",
)  # fmt: skip


@dataclass(frozen=True)
class StepSettings(RobotBenchSettings):
    """Settings of ``tmpc bench step``.

    Attributes
    ----------
    protocols:
        Streams measured (:data:`~tmpc.experiments.streams.STREAMS`): ``closed_loop``
        and ``iid`` read the test split of ``<data_dir>/<protocol>/<robot>``;
        ``closed_loop_switch`` is simulated (robots with a reference in θ) and uses
        the closed-loop models.
    methods:
        Methods timed (:data:`METHODS`); ``tinympc`` runs on the Crazyflie only.
    n_instances:
        θ per stream (its first ``n_instances``).
    repeats:
        Timed passes over each stream; every call counts in the statistics.
    warmup:
        Untimed calls of every method first, on the last θ of the stream.
    seed:
        Seed of the switch streams (initial state and targets).
    switch_period:
        Seconds between reference switches of ``closed_loop_switch``.
    data_dir:
        Folder holding ``<protocol>/<robot>`` datasets (as ``tmpc bench sweep``).
    split_seed:
        Seed of the datasets' train/test split (must match training).
    quiet:
        Print only the table.
    """

    protocols: tuple[str, ...] = ("closed_loop", "iid", "closed_loop_switch")
    methods: tuple[str, ...] = METHODS
    n_instances: int = 500
    repeats: int = 3
    warmup: int = 10
    seed: int = 0
    switch_period: float = 2.0
    data_dir: Path = Path("datasets")
    split_seed: int = 0
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.n_instances <= 0 or self.repeats <= 0 or self.warmup < 0:
            raise ConfigError("n_instances and repeats must be > 0 and warmup >= 0")
        if self.switch_period <= 0:
            raise ConfigError(f"switch_period must be > 0 s, got {self.switch_period}")
        for name, values, known in (
            ("protocols", self.protocols, STREAMS), ("methods", self.methods, METHODS)
        ):  # fmt: skip
            unknown = [value for value in values if value not in known]
            if unknown or not values:
                raise ConfigError(f"{name} must be among {', '.join(known)}, got {list(values)}")


@dataclass(frozen=True)
class Method:
    """One benchmarked method on one stream.

    Attributes
    ----------
    name:
        Its :data:`METHODS` entry.
    solve:
        The call a user makes: θ ↦ answer (the only thing timed).
    check:
        ``(θ, kept answer, z*) ↦`` :class:`~tmpc.experiments.lean_baselines.Checked`.
    keep:
        Copies what the answer's owner overwrites on its next call, right after the
        timed call (``None``: the answer itself is kept).
    reset:
        Called (inside the timed call) before the first step of each episode of a
        closed-loop stream: a controller forgets the previous episode's set
        (``None``: the method keeps its state across episodes, as a hot solver does).
    """

    name: str
    solve: Callable[[Any], Any]
    check: Callable[[Any, Any, Any], Checked]
    keep: Callable[[Any], Any] | None = None
    reset: Callable[[], None] | None = None


def baseline_methods(robot: Any, names: tuple[str, ...]) -> list[Method]:
    """The plain-solver methods among ``names`` for ``robot`` (fresh solver state)."""
    from tmpc.experiments.lean_baselines import (
        AdapterHot,
        LeanDaqp,
        TinyMpcHover,
        tinympc_available,
    )

    makers: dict[str, Callable[[], Any]] = {
        "daqp_lean_hot": lambda: LeanDaqp(robot.qp, hot=True),
        "daqp_lean_cold": lambda: LeanDaqp(robot.qp, hot=False),
        "daqp_hot": lambda: AdapterHot(robot.qp, "daqp"),
        "qpoases_hot": lambda: AdapterHot(robot.qp, "qpoases"),
    }
    if robot.name == "crazyflie" and tinympc_available():
        makers["tinympc"] = lambda: TinyMpcHover(robot)
    methods = []
    for name in names:
        if name in makers:
            solver = makers[name]()
            methods.append(Method(name, solver.solve, solver.check))
    return methods


def tmpc_methods(model_path: Path, names: tuple[str, ...]) -> list[Method]:
    """``tmpc_step`` and ``tmpc_step_transformer_only`` from ``model_path``, if among ``names``."""
    from tmpc.control.step import StepController

    return [
        _tmpc_method(name, StepController.load(model_path, use_previous=name == "tmpc_step"))
        for name in ("tmpc_step", "tmpc_step_transformer_only")
        if name in names
    ]


def _tmpc_method(name: str, controller: Any) -> Method:
    """A :class:`Method` of one step controller: ``step(θ)``; its full answer copied after."""
    from tmpc.experiments.lean_baselines import relative_dz
    from tmpc.qp.certificate import PROFILES, certify

    def keep(answer: Any) -> tuple[Any, Any, str, int]:
        result = controller.last_result()
        return result.z, result.y, result.candidate.name.lower(), result.rounds

    def check(theta: Any, kept: Any, z_star: Any) -> Checked:
        z, y, candidate, rounds = kept
        certificate = certify(controller.qp.instantiate(theta), z, y, PROFILES["default"])
        return Checked(certificate.optimal, relative_dz(z, z_star), candidate, rounds)

    return Method(name, controller.step, check, keep, controller.reset)


def time_stream(
    stream: Stream, methods: list[Method], settings: StepSettings, hard: Any = None
) -> pd.DataFrame:
    """Every method on every θ of ``stream``, round-robin; one row per timed call, with the
    step's flags (``hard``: :meth:`Stream.hard`, when given; ``start``)."""
    thetas, starts = stream.rows(), stream.starts()
    calls = {m.name: _indexed(m.solve, thetas, m.reset, starts) for m in methods}
    after = {m.name: _kept(m.keep) for m in methods if m.keep is not None}
    with single_thread(), _quiet_stdout("tinympc" in calls):
        timed = round_robin(calls, len(stream), settings.repeats, settings.warmup, after=after)
    rows = []
    for method in methods:
        rows += _call_rows(stream, method, timed[method.name])
    frame = pd.DataFrame(rows)
    if stream.start is not None:  # closed-loop streams: their episodes' first steps
        frame["start"] = stream.starts()[frame["instance"].to_numpy()]
    if hard is not None:
        frame["hard"] = np.asarray(hard, dtype=bool)[frame["instance"].to_numpy()]
    return frame


def _indexed(
    solve: Callable[[Any], Any],
    thetas: list[Any],
    reset: Callable[[], None] | None,
    starts: NDArray[np.bool_],
) -> Callable[[int], Any]:
    if reset is None:
        return lambda i: solve(thetas[i])

    def call(i: int) -> Any:
        if starts[i]:
            reset()
        return solve(thetas[i])

    return call


def _kept(keep: Callable[[Any], Any]) -> Callable[[int, Any], Any]:
    return lambda _, outcome: outcome if isinstance(outcome, TmpcError) else keep(outcome)


def _call_rows(stream: Stream, method: Method, timed: list[Timed[Any]]) -> list[dict[str, Any]]:
    """The checked calls of one method: time, certified, dz, candidate, iterations."""
    rows = []
    for i, record in enumerate(timed):
        for ns, outcome in zip(record.ns, record.outcomes, strict=True):
            if isinstance(outcome, TmpcError):
                checked = Checked(False, float("inf"), "error")
            else:
                checked = method.check(stream.thetas[i], outcome, stream.z_star[i])
            rows.append({
                "method": method.name, "instance": i, "segment": stream.segment[i],
                "us": ns * 1e-3, "certified": checked.certified, "dz": checked.dz,
                "candidate": checked.candidate or method.name, "iterations": checked.iterations,
            })  # fmt: skip
    return rows


def _quiet_stdout(active: bool) -> AbstractContextManager[None]:
    """File descriptor 1 on ``/dev/null`` while ``active``: TinyMPC 0.0.8 prints and flushes a
    line on every converged solve (its cost is then that of a ``/dev/null`` write)."""
    from tmpc.solvers.support import silenced

    return silenced() if active else nullcontext()


def _robot(model_path: Path) -> Any:
    """The robot the models in ``model_path`` were trained for (as ``tmpc bench sweep``)."""
    from tmpc.learn.checkpoint import read_model_json
    from tmpc.learn.deploy import rebuild_robot

    return rebuild_robot(read_model_json(model_path / "transformer"))


def bench_stream(settings: StepSettings, robot_name: str, kind: str, notes: list[str]) -> Any:
    """``step.csv`` rows of one (robot, stream), or ``None`` (with a note) when it has none."""
    from tmpc.experiments.streams import dataset_stream, has_reference, switch_stream

    model_path = settings.model_dir / STREAMS[kind] / robot_name
    robot = _robot(model_path)
    n = settings.n_instances
    if kind == "closed_loop_switch":
        if not has_reference(robot):
            notes.append(f"{robot_name}: no reference in θ, no {kind} stream")
            return None
        stream = switch_stream(robot, n, settings.switch_period, settings.seed)
    else:
        stream = dataset_stream(settings.data_dir, robot_name, kind, n, settings.split_seed)
    methods = baseline_methods(robot, settings.methods)
    methods += tmpc_methods(model_path, settings.methods)
    hard = stream.hard(robot.qp)
    wanted = "tinympc" in settings.methods and robot_name == "crazyflie"
    if wanted and not any(m.name == "tinympc" for m in methods):
        notes.append("skipped tinympc: `import tinympc` fails (pip install tinympc)")
    calls = time_stream(stream, methods, settings, hard)
    return summarise(calls, robot_name, kind)


def run_step(settings: StepSettings) -> pd.DataFrame:
    """Every stream of every robot; writes ``step.csv`` and ``step_run/run.json`` into ``out``."""
    from tmpc.provenance import write_run_info

    notes: list[str] = []
    frames = []
    for robot_name in settings.robots:
        for kind in settings.protocols:
            frame = bench_stream(settings, robot_name, kind, notes)
            if frame is not None:
                frames.append(frame)
                if not settings.quiet:
                    print(format_step_table(frame))
    if not frames:
        raise ConfigError(f"no stream to measure for robots {list(settings.robots)}: {notes}")
    table = pd.concat(frames, ignore_index=True)
    segments = ["all", *FLAG_SEGMENTS, *sorted(set(table["segment"]) - {"all", *FLAG_SEGMENTS})]
    orders = {
        "robot": settings.robots, "protocol": settings.protocols, "segment": segments,
        "method": METHODS,
    }  # fmt: skip
    table = table.sort_values(
        list(orders),
        key=lambda column: column.map({v: k for k, v in enumerate(orders[str(column.name)])}),
        kind="stable",
    )
    shares = [c for c in table.columns if c.startswith("share_")]
    table = table[[*COLUMNS, *shares]]
    settings.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(settings.out / "step.csv", index=False)
    notes = list(dict.fromkeys(notes))
    write_run_info(settings.out / "step_run", settings, command="tmpc bench step", notes=notes)
    for note in notes:
        print(note)
    return table


def run(settings: StepSettings) -> int:
    """Entry point of ``tmpc bench step``."""
    table = run_step(settings)
    print(format_step_table(table))
    return 0
