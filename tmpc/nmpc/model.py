r"""A transformer over obstacle tokens that predicts which obstacles are active.

Tokens
------
One token per obstacle and one for the robot/goal, in the frame with origin
p_0 and x-axis towards the goal (so that predictions do not depend on where the
scene lies or how it is rotated), lengths divided by the reach radius ρ
(:meth:`~tmpc.nmpc.problem.NMPCProblem.reach_radius`):

* robot token (5): ‖g − p_0‖/ρ, cos and sin of the heading relative to the goal
  direction, v/v_max, 1;
* obstacle token (10): centre relative to p_0 in the goal frame (2) and in the
  heading frame (2), centre relative to the goal (2), (r_j + δ)/ρ, the free
  distance to p_0, to the goal and to the start–goal segment (3).

Labels: one per obstacle, *active at some stage* of the optimum
(:mod:`tmpc.nmpc.dataset`). A per-(stage, obstacle) label would remove more
rows, but an obstacle active at stage k is nearly active at k ± 1 and moves
between stages from one solve to the next (repair, closed loop); keeping all N
rows of a kept obstacle costs N two-entry rows and makes the prediction a
token-level classification, which is what attention over obstacles is for.

Model: separate linear embeddings of the two token kinds, a
``torch.nn.TransformerEncoder`` (every obstacle attends to the robot and to
the other obstacles), a linear head giving one logit per obstacle. Trained with
a class-weighted binary cross-entropy (active obstacles are rare); an obstacle
is kept when its probability is at least ``threshold``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tmpc.config import from_dict, progress_bar, to_dict
from tmpc.errors import CheckpointError, ConfigError, DataNotFoundError
from tmpc.nmpc.dataset import NMPCDataset
from tmpc.nmpc.problem import NMPCProblem, Scene

__all__ = [
    "N_OBSTACLE_FEATURES",
    "N_ROBOT_FEATURES",
    "ModelConfig",
    "TrainedModel",
    "TransformerPredictor",
    "load_model",
    "token_features",
    "train_model",
]

FloatArray = NDArray[np.float64]
N_ROBOT_FEATURES, N_OBSTACLE_FEATURES = 5, 10


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and training of the obstacle transformer.

    Attributes
    ----------
    d_model, heads, layers, feedforward:
        Width, attention heads, encoder layers and feed-forward width.
    epochs, batch_size, learning_rate, weight_decay:
        AdamW training settings.
    pos_weight:
        Weight of the positive (active) class in the loss.
    threshold:
        Keep an obstacle when its predicted probability is >= this.
    validation_fraction:
        Share of the dataset held out for the reported metrics.
    seed:
        Seed of initialisation, split and batch order.
    """

    d_model: int = 32
    heads: int = 4
    layers: int = 2
    feedforward: int = 64
    epochs: int = 40
    batch_size: int = 32
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    pos_weight: float = 4.0
    threshold: float = 0.2
    validation_fraction: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise ConfigError("ModelConfig.d_model must be a multiple of heads")
        if not 0 < self.threshold < 1 or not 0 <= self.validation_fraction < 1:
            raise ConfigError("ModelConfig.threshold in (0, 1), validation_fraction in [0, 1)")


def token_features(problem: NMPCProblem, scene: Scene) -> tuple[FloatArray, FloatArray]:
    """``(5,)`` robot token and ``(K, 10)`` obstacle tokens of ``scene`` (module docstring)."""
    reach = problem.reach_radius()
    p0, psi, speed = scene.initial_state[:2], scene.initial_state[2], scene.initial_state[3]
    to_goal = scene.goal - p0
    distance = float(np.linalg.norm(to_goal))
    phi = float(np.arctan2(to_goal[1], to_goal[0])) if distance > 1e-9 else psi
    goal_frame = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
    heading_frame = np.array([[np.cos(psi), np.sin(psi)], [-np.sin(psi), np.cos(psi)]])
    robot = np.array(
        [
            distance / reach,
            np.cos(psi - phi),
            np.sin(psi - phi),
            speed / problem.config.max_speed,
            1,
        ]
    )
    rel = scene.centres - p0
    radius = problem.inflated_radii(scene)
    along = np.clip(rel @ goal_frame[0] / max(distance, 1e-9), 0.0, 1.0)
    nearest = p0 + along[:, None] * to_goal
    obstacles = np.column_stack(
        [
            rel @ goal_frame.T / reach,
            rel @ heading_frame.T / reach,
            (scene.centres - scene.goal) @ goal_frame.T / reach,
            radius / reach,
            (np.linalg.norm(rel, axis=1) - radius) / reach,
            (np.linalg.norm(scene.centres - scene.goal, axis=1) - radius) / reach,
            (np.linalg.norm(scene.centres - nearest, axis=1) - radius) / reach,
        ]
    )
    return robot, obstacles.reshape(-1, N_OBSTACLE_FEATURES)


def _network(config: ModelConfig) -> Any:
    import torch
    from torch import nn

    class ObstacleTransformer(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.robot = nn.Linear(N_ROBOT_FEATURES, config.d_model)
            self.obstacle = nn.Linear(N_OBSTACLE_FEATURES, config.d_model)
            layer = nn.TransformerEncoderLayer(
                config.d_model, config.heads, config.feedforward, dropout=0.0, batch_first=True
            )
            self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
            self.head = nn.Linear(config.d_model, 1)

        def forward(self, robot: torch.Tensor, obstacles: torch.Tensor) -> torch.Tensor:
            tokens = torch.cat([self.robot(robot)[:, None, :], self.obstacle(obstacles)], dim=1)
            return self.head(self.encoder(tokens)[:, 1:, :]).squeeze(-1)

    return ObstacleTransformer()


@dataclass
class TrainedModel:
    """A trained network with its config, loss history and validation metrics."""

    network: Any
    config: ModelConfig
    history: list[float] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)

    def probabilities(self, problem: NMPCProblem, scene: Scene) -> FloatArray:
        """``(K,)`` predicted probability that each obstacle is active."""
        import torch

        if scene.n_obstacles == 0:
            return np.zeros(0)
        robot, obstacles = token_features(problem, scene)
        with torch.no_grad():
            logits = self.network(
                torch.as_tensor(robot[None], dtype=torch.float32),
                torch.as_tensor(obstacles[None], dtype=torch.float32),
            )
        return np.asarray(torch.sigmoid(logits)[0].numpy(), dtype=float)

    def save(self, path: Path | str, problem: NMPCProblem) -> Path:
        """Write the weights, configs and metrics to ``path`` (``torch.save``)."""
        import torch

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "kind": "tmpc.nmpc.model",
            "state": self.network.state_dict(),
            "config": to_dict(self.config),
            "problem": to_dict(problem.config),
            "metrics": self.metrics,
            "history": self.history,
        }
        torch.save(payload, path)
        return path


def load_model(path: Path | str, problem: NMPCProblem) -> TrainedModel:
    """Read a model written by :meth:`TrainedModel.save` for the same problem config."""
    import torch

    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"NMPC model {path} not found; train one with `tmpc bench nmpc`")
    try:
        payload = torch.load(path, weights_only=True)
    except Exception as error:  # torch raises several types for corrupt files
        raise CheckpointError(f"{path} is not a readable NMPC model: {error}") from error
    if not isinstance(payload, dict) or payload.get("kind") != "tmpc.nmpc.model":
        raise CheckpointError(f"{path} is not an NMPC model file")
    if payload["problem"] != to_dict(problem.config):
        raise CheckpointError(f"{path} was trained for another NMPC config; retrain it")
    config = from_dict(ModelConfig, payload["config"])
    network = _network(config)
    network.load_state_dict(payload["state"])
    network.eval()
    return TrainedModel(network, config, list(payload["history"]), dict(payload["metrics"]))


def train_model(
    dataset: NMPCDataset, problem: NMPCProblem, config: ModelConfig, progress: bool = False
) -> TrainedModel:
    """Train on ``dataset`` (batches of equal K), report validation recall and precision."""
    import torch

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    order = rng.permutation(len(dataset))
    n_val = round(config.validation_fraction * len(dataset))
    validation, train = order[:n_val], order[n_val:]
    if train.size == 0:
        raise ConfigError("the NMPC dataset is too small to train on; draw more instances")
    tensors = [_tensors(problem, dataset, i) for i in range(len(dataset))]
    network = _network(config)
    optimiser = torch.optim.AdamW(
        network.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor(config.pos_weight))
    history, start = [], time.perf_counter()
    for _ in progress_bar(range(config.epochs), quiet=not progress, desc="nmpc model"):
        network.train()
        total = 0.0
        for batch in _batches(dataset, train, config.batch_size, rng):
            robot = torch.stack([tensors[i][0] for i in batch])
            obstacles = torch.stack([tensors[i][1] for i in batch])
            labels = torch.stack([tensors[i][2] for i in batch])
            loss = loss_fn(network(robot, obstacles), labels)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        history.append(total / train.size)
    network.eval()
    model = TrainedModel(network, config, history)
    model.metrics = _metrics(model, problem, dataset, validation if n_val else train)
    model.metrics["train_seconds"] = time.perf_counter() - start
    return model


def _tensors(problem: NMPCProblem, dataset: NMPCDataset, i: int) -> tuple[Any, Any, Any]:
    import torch

    robot, obstacles = token_features(problem, dataset.scenes[i])
    return (
        torch.as_tensor(robot, dtype=torch.float32),
        torch.as_tensor(obstacles, dtype=torch.float32),
        torch.as_tensor(dataset.active[i], dtype=torch.float32),
    )


def _batches(
    dataset: NMPCDataset, indices: NDArray[np.int64], size: int, rng: np.random.Generator
) -> list[list[int]]:
    """Shuffled batches of instances with the same K (no padding needed)."""
    groups: dict[int, list[int]] = {}
    for i in rng.permutation(indices):
        groups.setdefault(dataset.scenes[int(i)].n_obstacles, []).append(int(i))
    batches = [g[s : s + size] for g in groups.values() for s in range(0, len(g), size)]
    return [batches[b] for b in rng.permutation(len(batches))]


def _metrics(
    model: TrainedModel, problem: NMPCProblem, dataset: NMPCDataset, indices: NDArray[np.int64]
) -> dict[str, float]:
    hits = predicted = actual = exact = covered = 0
    for i in indices:
        keep = model.probabilities(problem, dataset.scenes[int(i)]) >= model.config.threshold
        label = dataset.active[int(i)]
        hits += int(np.sum(keep & label))
        predicted += int(keep.sum())
        actual += int(label.sum())
        exact += int(np.array_equal(keep, label))
        covered += int(not np.any(label & ~keep))
    n = max(len(indices), 1)
    return {
        "recall": hits / max(actual, 1),
        "precision": hits / max(predicted, 1),
        "exact_set_accuracy": exact / n,
        "covers_active_set": covered / n,
        "validation_instances": float(len(indices)),
    }


class TransformerPredictor:
    """``scene -> (K,) keep mask``: obstacles whose predicted probability >= threshold."""

    def __init__(
        self, model: TrainedModel, problem: NMPCProblem, threshold: float | None = None
    ) -> None:
        self.model = model
        self.problem = problem
        self.threshold = model.config.threshold if threshold is None else threshold

    def __call__(self, scene: Scene) -> NDArray[np.bool_]:
        return np.asarray(self.model.probabilities(self.problem, scene) >= self.threshold)
