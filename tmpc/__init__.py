"""tmpc: TransformerMPC reproduced — learned active sets for certified, faster MPC.

The names a user needs are importable from here; everything else keeps its
module path (see the README's architecture section for the layers)::

    import tmpc

    robot = tmpc.load_robot("crazyflie")
    qp = robot.qp.instantiate(robot.sample(1, seed=0)[0])
    solution = tmpc.solve(qp, "daqp")             # certified by its KKT residuals
    controller = tmpc.TransformerMPC.load("models/closed_loop/crazyflie", solver="daqp")
    step = tmpc.StepController.load("models/closed_loop/crazyflie")  # the certified fast step
    u, candidate = step.step(robot.sample(1, seed=1)[0])

* problem: :class:`QP`, :class:`ParametricQP`, :func:`certify` (:class:`Certificate`,
  :class:`Tolerances`), :class:`LinearMPC`;
* robots: :func:`load_robot` (Upkie, Crazyflie, Atlas) and :data:`ROBOTS`;
* solvers: :func:`solve` over :data:`SOLVERS` (and :func:`available_solvers`),
  returning a :class:`Solution`; :class:`WarmStart`;
* control: :class:`TransformerMPC` (predict → reduce → solve → verify → repair → full),
  :class:`PipelineConfig`, :class:`Result`; :class:`StepController` (one exact MPC
  step per call: previous shifted set → prediction → hot DAQP, every answer certified);
* the errors, all subclasses of :class:`TmpcError`.

Imports are lazy: ``import tmpc`` loads neither a solver backend nor PyTorch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from tmpc.errors import (
    CheckpointError,
    ConfigError,
    CorruptDataError,
    DataNotFoundError,
    InfeasibleProblemError,
    InvalidParameterError,
    InvalidProblemError,
    KKTError,
    NonConvexError,
    SingularKKTError,
    SolverError,
    SolverFailedError,
    SolverNotAvailableError,
    TmpcError,
    UnboundedProblemError,
    WrongActiveSetError,
)

if TYPE_CHECKING:
    from tmpc.control.loop import TransformerMPC
    from tmpc.control.step import StepController
    from tmpc.control.types import PipelineConfig, Result
    from tmpc.mpc.linear_mpc import LinearMPC
    from tmpc.qp.certificate import Certificate, Tolerances, certify
    from tmpc.qp.parametric import ParametricQP
    from tmpc.qp.program import QP
    from tmpc.qp.solution import Solution, WarmStart
    from tmpc.robots import ROBOTS
    from tmpc.robots import load as load_robot
    from tmpc.solvers import SOLVERS, available_solvers, solve

__version__ = "0.1.0"

# The public names by the module that defines them, resolved on first access (PEP 562);
# ``load_robot`` is ``tmpc.robots.load``.
_HOMES: dict[str, tuple[str, ...]] = {
    "tmpc.qp.program": ("QP",),
    "tmpc.qp.parametric": ("ParametricQP",),
    "tmpc.qp.certificate": ("Certificate", "Tolerances", "certify"),
    "tmpc.qp.solution": ("Solution", "WarmStart"),
    "tmpc.mpc.linear_mpc": ("LinearMPC",),
    "tmpc.robots": ("ROBOTS", "load_robot"),
    "tmpc.solvers": ("SOLVERS", "available_solvers", "solve"),
    "tmpc.control.loop": ("TransformerMPC",),
    "tmpc.control.step": ("StepController",),
    "tmpc.control.types": ("PipelineConfig", "Result"),
}
_LAZY = {name: module for module, names in _HOMES.items() for name in names}

__all__ = [
    "QP",
    "ROBOTS",
    "SOLVERS",
    "Certificate",
    "CheckpointError",
    "ConfigError",
    "CorruptDataError",
    "DataNotFoundError",
    "InfeasibleProblemError",
    "InvalidParameterError",
    "InvalidProblemError",
    "KKTError",
    "LinearMPC",
    "NonConvexError",
    "ParametricQP",
    "PipelineConfig",
    "Result",
    "SingularKKTError",
    "Solution",
    "SolverError",
    "SolverFailedError",
    "SolverNotAvailableError",
    "StepController",
    "TmpcError",
    "Tolerances",
    "TransformerMPC",
    "UnboundedProblemError",
    "WarmStart",
    "WrongActiveSetError",
    "__version__",
    "available_solvers",
    "certify",
    "load_robot",
    "solve",
]


def __getattr__(name: str) -> Any:
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'tmpc' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), "load" if name == "load_robot" else name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
