"""Random obstacle scenes θ for datasets, tests and the benchmark.

A scene of K obstacles is drawn as follows (all lengths in m):

1. the start position uniformly in the square ``[-start_box, start_box]²``, the
   goal at a distance drawn in ``goal_distance`` in a uniform direction, the
   heading towards the goal plus Gaussian noise (``heading_std`` rad), the speed
   uniform in ``start_speed`` m/s;
2. ``min(K, path_obstacles)`` obstacles centred on the start–goal segment (a
   uniform fraction of it) with a Gaussian lateral offset (``path_offset_std``):
   the ones a trajectory has to go around;
3. the others uniformly in a square world of side
   ``max(min_world_size, sqrt(K / obstacle_density))`` centred between start and
   goal: the density stays constant as K grows, so large K means a large map
   with a roughly constant number of obstacles near the robot;
4. radii uniform in ``radius``; an obstacle closer than ``start_clearance`` to the
   start or ``goal_clearance`` to the goal (surface distance, margin included)
   is redrawn.

Same config, K and seed give the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tmpc.errors import ConfigError
from tmpc.nmpc.problem import NMPCProblem, Scene

__all__ = ["ScenarioConfig", "sample_scene", "sample_scenes"]


@dataclass(frozen=True)
class ScenarioConfig:
    """Distribution of obstacle scenes (see the module docstring).

    Attributes
    ----------
    start_box:
        Half-side [m] of the square the start is drawn in.
    goal_distance:
        (min, max) start–goal distance [m].
    heading_std:
        Standard deviation [rad] of the start heading around the goal direction.
    start_speed:
        (min, max) start speed [m/s].
    path_obstacles:
        Number of obstacles placed along the start–goal segment.
    path_offset_std:
        Standard deviation [m] of their lateral offset from the segment.
    obstacle_density:
        Obstacles per m² of the world square.
    min_world_size:
        Smallest side [m] of the world square.
    radius:
        (min, max) obstacle radius [m].
    start_clearance:
        Least free distance [m] between the start and an inflated obstacle.
    goal_clearance:
        Least free distance [m] between the goal and an inflated obstacle.
    """

    start_box: float = 2.0
    goal_distance: tuple[float, float] = (3.0, 6.0)
    heading_std: float = 0.5
    start_speed: tuple[float, float] = (0.0, 1.0)
    path_obstacles: int = 3
    path_offset_std: float = 0.4
    obstacle_density: float = 0.25
    min_world_size: float = 8.0
    radius: tuple[float, float] = (0.2, 0.6)
    start_clearance: float = 0.5
    goal_clearance: float = 0.2

    def __post_init__(self) -> None:
        for name in ("goal_distance", "start_speed", "radius"):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise ConfigError(f"ScenarioConfig.{name} must satisfy 0 <= min <= max")
        if self.obstacle_density <= 0 or self.min_world_size <= 0:
            raise ConfigError("ScenarioConfig.obstacle_density and min_world_size must be > 0")
        if self.path_obstacles < 0:
            raise ConfigError("ScenarioConfig.path_obstacles must be >= 0")


def sample_scene(
    problem: NMPCProblem, config: ScenarioConfig, n_obstacles: int, seed: int
) -> Scene:
    """One scene of ``n_obstacles`` obstacles, deterministic in ``seed``."""
    if n_obstacles < 0:
        raise ConfigError(f"n_obstacles must be >= 0, got {n_obstacles}")
    rng = np.random.default_rng(seed)
    start = rng.uniform(-config.start_box, config.start_box, 2)
    direction = rng.uniform(-np.pi, np.pi)
    goal = start + rng.uniform(*config.goal_distance) * np.array(
        [np.cos(direction), np.sin(direction)]
    )
    heading = direction + config.heading_std * rng.standard_normal()
    x0 = np.array([*start, heading, rng.uniform(*config.start_speed)])
    side = max(config.min_world_size, np.sqrt(n_obstacles / config.obstacle_density))
    middle = (start + goal) / 2
    normal = np.array([-np.sin(direction), np.cos(direction)])
    margin = problem.config.safety_margin
    centres = np.zeros((n_obstacles, 2))
    radii = np.zeros(n_obstacles)
    for j in range(n_obstacles):
        for _ in range(1000):
            if j < config.path_obstacles:
                along = start + rng.uniform(0.15, 0.9) * (goal - start)
                centre = along + config.path_offset_std * rng.standard_normal() * normal
            else:
                centre = middle + rng.uniform(-side / 2, side / 2, 2)
            radius = rng.uniform(*config.radius)
            free_start = np.linalg.norm(centre - start) - radius - margin
            free_goal = np.linalg.norm(centre - goal) - radius - margin
            if free_start >= config.start_clearance and free_goal >= config.goal_clearance:
                break
        else:  # pragma: no cover - needs an absurd config
            raise ConfigError("could not place an obstacle clear of start and goal; shrink radii")
        centres[j], radii[j] = centre, radius
    return Scene(x0, goal, centres, radii)


def sample_scenes(
    problem: NMPCProblem, config: ScenarioConfig, n_obstacles: int, count: int, seed: int
) -> list[Scene]:
    """``count`` scenes of ``n_obstacles`` obstacles, scene i seeded by ``(seed, i)``."""
    seeds = np.random.SeedSequence(seed).spawn(count)
    return [sample_scene(problem, config, n_obstacles, int(s.generate_state(1)[0])) for s in seeds]
