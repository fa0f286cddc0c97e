"""What a dataset is made of: the robot to build and the generation settings.

:class:`RobotSpec` names the robot (a registry name or an importable factory)
and :class:`GenerationConfig` holds every setting of ``tmpc data``. Both are
plain records, shared by the driver (:mod:`tmpc.datasets.generate`) and the
unit of work (:mod:`tmpc.datasets.chunks`) that runs on every worker.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from typing import Any, Literal

from tmpc.errors import ConfigError, SolverNotAvailableError
from tmpc.qp.certificate import PROFILES
from tmpc.robots.base import Robot
from tmpc.solvers import solver_name

__all__ = ["PROTOCOLS", "GenerationConfig", "RobotSpec", "Sampler", "protocol_of"]

Sampler = Literal["random", "closed_loop"]

#: The two evaluation protocols and the sampler that makes each one's data:
#: ``closed_loop`` (the paper's: θ visited by the MPC along episodes from random
#: initial states; split by episode) and ``iid`` (θ drawn i.i.d. from the robot's box).
PROTOCOLS: dict[str, Sampler] = {"closed_loop": "closed_loop", "iid": "random"}


def protocol_of(sampler: str) -> str:
    """The protocol (``closed_loop`` or ``iid``) of data made by ``sampler``."""
    for protocol, made_by in PROTOCOLS.items():
        if made_by == sampler:
            return protocol
    raise ConfigError(f"unknown sampler {sampler!r}; samplers: {', '.join(PROTOCOLS.values())}")


@dataclass(frozen=True)
class GenerationConfig:
    """How a dataset is generated (everything its content depends on).

    Attributes
    ----------
    n:
        Number of sampled instances (stored ones plus failures), > 0.
    seed:
        Master seed; chunk ``k`` samples with :func:`chunk_seed` ``(seed, k)``.
    sampler:
        ``"random"``: ``robot.sample`` (the robot's documented distribution);
        ``"closed_loop"``: parameters visited by the MPC from random initial states.
    solver:
        The solver tried first on every instance.
    fallback_solvers:
        Solvers tried in order on an instance whose answer did not certify.
    chunk_size:
        Instances per chunk file (the unit of work and of resuming), > 0.
    tolerances:
        Name of the :data:`tmpc.qp.certificate.PROFILES` entry every answer is
        certified at; it also defines the labels (its ``active``/``strong``).
    episode_steps:
        Closed-loop sampler: MPC steps per episode (sampling periods), > 0; it
        divides ``chunk_size``. Instance ``i`` is step ``i % episode_steps`` of
        episode ``i // episode_steps``. Longer episodes spend more steps near
        the target, where no constraint is active: the share of empty active
        sets grows with it (the dataset card gives the share per step).
    """

    n: int = 20000
    seed: int = 0
    sampler: Sampler = "random"
    solver: str = "daqp"
    fallback_solvers: tuple[str, ...] = ("piqp", "proxqp")
    chunk_size: int = 1000
    tolerances: str = "default"
    episode_steps: int = 50

    def __post_init__(self) -> None:
        for name in ("n", "chunk_size", "episode_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.sampler not in ("random", "closed_loop"):
            raise ConfigError(f"sampler must be 'random' or 'closed_loop', got {self.sampler!r}")
        if self.sampler == "closed_loop" and self.chunk_size % self.episode_steps:
            raise ConfigError(
                f"closed_loop sampler: chunk_size ({self.chunk_size}) must be a multiple of "
                f"episode_steps ({self.episode_steps}) so that no episode spans two chunks "
                "(instance i then belongs to episode i // episode_steps)"
            )
        if self.tolerances not in PROFILES:
            raise ConfigError(
                f"tolerances must name a profile ({', '.join(PROFILES)}), got {self.tolerances!r}"
            )
        if isinstance(self.fallback_solvers, str | list):
            raise ConfigError("fallback_solvers must be a tuple of solver names")
        object.__setattr__(self, "solver", solver_name(self.solver))  # any case: --solver DAQP
        object.__setattr__(self, "fallback_solvers", tuple(map(solver_name, self.fallback_solvers)))

    @property
    def solvers(self) -> tuple[str, ...]:
        """``solver`` then the fallbacks, without repetition."""
        return tuple(dict.fromkeys((self.solver, *self.fallback_solvers)))

    def check_solvers(self) -> None:
        """Raise :class:`SolverNotAvailableError` unless every solver is installed."""
        from tmpc.solvers import available_solvers

        available = available_solvers()
        missing = [name for name in self.solvers if name not in available]
        if missing:
            raise SolverNotAvailableError(
                f"solver(s) {', '.join(missing)} not available; installed solvers: "
                f"{', '.join(sorted(available))} (set --solver / --fallback-solvers)"
            )


@dataclass(frozen=True)
class RobotSpec:
    """What a worker needs to rebuild a robot: its name and config overrides.

    Attributes
    ----------
    name:
        A registry name (``"upkie"``, ``"crazyflie"``, ``"atlas"``, built by
        :func:`tmpc.robots.load`) or an import path ``"package.module:factory"``
        of a callable returning a :class:`~tmpc.robots.base.Robot` (your own MPC
        problem; it must be importable on every worker).
    overrides:
        Config fields passed to the factory as keyword arguments (plain data).
    """

    name: str
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """A string identifying the spec (worker-side cache key)."""
        return json.dumps([self.name, self.overrides], sort_keys=True, default=str)

    def build(self) -> Robot:
        """The robot, or a :class:`ConfigError` / :class:`DataNotFoundError` saying why not."""
        if ":" in self.name:
            module_name, _, attribute = self.name.partition(":")
            try:
                factory = getattr(importlib.import_module(module_name), attribute)
            except (ImportError, AttributeError) as error:
                raise ConfigError(
                    f"cannot import the robot factory {self.name!r} ({error}); give a registry "
                    "name (upkie, crazyflie, atlas) or an importable 'module:callable'"
                ) from error
            robot = factory(**self.overrides)
        else:
            from tmpc.robots import load

            robot = load(self.name, **self.overrides)
        if not isinstance(robot, Robot):
            raise ConfigError(
                f"{self.name!r} built a {type(robot).__name__}, not a tmpc.robots.base.Robot"
            )
        return robot
