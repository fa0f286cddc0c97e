"""The paper's three robots as parametric MPC problems.

>>> import tmpc.robots
>>> robot = tmpc.robots.load("crazyflie", control_rate_hz=50.0)   # doctest: +SKIP
>>> robot.qp, robot.layout, robot.sample(10, seed=0)              # doctest: +SKIP

=============  ===================================================  =====  ====  ====
name           problem                                              n      m     d
=============  ===================================================  =====  ====  ====
``upkie``      wheeled inverted pendulum balancer, condensed        50     100   5
``crazyflie``  Crazyflie hover (TinyMPC), condensed                 40     320   15
``atlas``      Atlas one-foot balancing (ReLU-QP export)            58     116   58
=============  ===================================================  =====  ====  ====

Each module documents its model, config fields (with units) and sampler.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

from tmpc.config import apply_overrides
from tmpc.errors import ConfigError
from tmpc.robots.base import ClosedLoop, Controller, ParameterLayout, Robot

__all__ = [
    "ROBOTS",
    "ClosedLoop",
    "Controller",
    "ParameterLayout",
    "Robot",
    "config_class",
    "load",
]

#: Robot name → (module, robot class, config class).
_REGISTRY: dict[str, tuple[str, str, str]] = {
    "upkie": ("tmpc.robots.upkie", "Upkie", "UpkieConfig"),
    "crazyflie": ("tmpc.robots.crazyflie", "Crazyflie", "CrazyflieConfig"),
    "atlas": ("tmpc.robots.atlas", "Atlas", "AtlasConfig"),
}

#: The robot names :func:`load` accepts, in the paper's order.
ROBOTS: tuple[str, ...] = tuple(_REGISTRY)


def _lookup(name: str) -> tuple[Any, Any]:
    if name not in _REGISTRY:
        raise ConfigError(f"unknown robot {name!r}; choose one of: {', '.join(ROBOTS)}")
    module_name, robot_class, config_class_name = _REGISTRY[name]
    module = importlib.import_module(module_name)
    return getattr(module, robot_class), getattr(module, config_class_name)


def config_class(name: str) -> type:
    """The config dataclass of robot ``name`` (for YAML / CLI validation)."""
    return _lookup(name)[1]


def load(name: str, **overrides: Any) -> Robot:
    """The robot ``name`` with its default config updated by ``overrides``.

    Overrides are checked by :func:`tmpc.config.apply_overrides`: an unknown
    field or a value of the wrong type raises :class:`~tmpc.errors.ConfigError`,
    and so does a value the config rejects (e.g. ``horizon=0``). A config
    dataclass instance may also be passed as ``config=``.
    """
    robot_cls, config_cls = _lookup(name)
    config = overrides.pop("config", None)
    if config is None:
        config = config_cls()
    elif not isinstance(config, config_cls):
        raise ConfigError(
            f"config for {name!r} must be a {config_cls.__name__}, got {type(config).__name__}"
        )
    if overrides:
        config = apply_overrides(config, overrides, where=f"{name} config")
    assert dataclasses.is_dataclass(config)
    return robot_cls(config)
