r"""The training loop of Π^c and Π^w: AdamW, cosine decay, early stopping.

Losses (``TrainConfig.loss``), on logits ``ℓ`` and labels ``a ∈ {0, 1}``:

* ``"bce"`` (default for Π^c) — binary cross-entropy with a positive-class
  weight ``w`` (``positive_weight``), so that missing an active row (which
  makes the reduced QP inexact) costs ``w`` times a false alarm (which only
  keeps one row too many):
  ``-w a log σ(ℓ) - (1 - a) log(1 - σ(ℓ))``;
* ``"mse"`` — the paper's loss, ``(σ(ℓ) - a)²``;
* Π^w always uses the mean squared error on standardised ``z*``.

Determinism: the seed fixes the initial weights and the batch order
(``torch.manual_seed`` and a seeded ``torch.Generator``); deterministic
algorithms are requested and CPU training runs on ``threads`` threads (1 by
default), so the same data, config and seed give the same weights.
"""

from __future__ import annotations

import copy
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from tmpc.config import progress_bar
from tmpc.errors import ConfigError

__all__ = ["FitResult", "TrainConfig", "fit", "make_loss", "prefit_linear", "resolve_device"]


@dataclass(frozen=True)
class TrainConfig:
    """How a transformer is trained.

    Attributes
    ----------
    epochs:
        Maximum number of passes over the training split.
    batch_size:
        Instances per gradient step.
    learning_rate:
        Peak AdamW learning rate (cosine-decayed to 5 % over ``epochs``).
    weight_decay:
        AdamW decoupled weight decay.
    patience:
        Stop after this many epochs without a better validation score.
    selection:
        The validation score that picks the epoch kept: ``"loss"`` (the
        training loss on the validation split) or, for Π^c, ``"exact"``
        (exact-set accuracy at threshold 0.5, ties broken by the loss).
    loss:
        ``"bce"`` (weighted binary cross-entropy) or ``"mse"`` (the paper's);
        Π^c only.
    positive_weight:
        Weight of an active row's term in the BCE loss (``>= 1``). The default
        1 is measured: on the default datasets a weight of 4 lowered the exact
        accuracy at threshold 0.5 (Crazyflie 38.6 → 31.4 %, Atlas 84.4 →
        82.4 %) without a better reduction at the coverage threshold (which is
        what secures coverage).
    threads:
        CPU threads of PyTorch during training.
    prefit_iterations:
        L-BFGS iterations of the linear skip's pre-fit (logistic regression).
    prefit_l2:
        Ridge weight of that pre-fit (on the mean loss; ~0: the boundaries of
        the active set are sharp, a weak penalty fits them best).
    """

    epochs: int = 500
    batch_size: int = 256
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    patience: int = 40
    selection: Literal["loss", "exact"] = "loss"
    loss: Literal["bce", "mse"] = "bce"
    positive_weight: float = 1.0
    threads: int = 1
    prefit_iterations: int = 1000
    prefit_l2: float = 1e-9

    def __post_init__(self) -> None:
        if self.epochs <= 0 or self.batch_size <= 0 or self.patience <= 0:
            raise ConfigError("TrainConfig: epochs, batch_size and patience must be positive")
        if self.learning_rate <= 0 or self.weight_decay < 0 or self.positive_weight < 1:
            raise ConfigError(
                "TrainConfig: learning_rate must be > 0, weight_decay >= 0, positive_weight >= 1"
            )
        if self.threads <= 0 or self.prefit_iterations <= 0 or self.prefit_l2 < 0:
            raise ConfigError(
                "TrainConfig: threads and prefit_iterations must be positive, prefit_l2 >= 0"
            )


@dataclass
class FitResult:
    """What :func:`fit` returns besides the trained model (restored to its best epoch).

    Attributes
    ----------
    train_loss, validation_loss:
        Loss per epoch (mean over instances).
    validation_exact:
        Π^c: exact-set accuracy at threshold 0.5 per epoch on the validation split.
    best_epoch:
        Epoch (0-based) whose weights were kept; ``-1`` for the initial weights
        (e.g. the pre-fitted linear model) when no epoch improved on them.
    seconds:
        Wall-clock training time.
    device:
        Where it trained (``"cpu"``, ``"cuda"``).
    """

    train_loss: list[float] = field(default_factory=list)
    validation_loss: list[float] = field(default_factory=list)
    validation_exact: list[float] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0
    device: str = "cpu"


LossFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def make_loss(kind: str, positive_weight: float = 1.0) -> LossFn:
    """The loss of the module docstring: ``"bce"``, ``"mse"`` (Π^c) or ``"regression"``."""
    if kind == "bce":
        weight = torch.tensor(positive_weight)
        return lambda logits, y: nn.functional.binary_cross_entropy_with_logits(
            logits, y, pos_weight=weight.to(logits.device)
        )
    if kind == "mse":
        return lambda logits, y: torch.mean((torch.sigmoid(logits) - y) ** 2)
    if kind == "regression":
        return lambda output, y: torch.mean((output - y) ** 2)
    raise ConfigError(f"unknown loss {kind!r}; use 'bce', 'mse' or 'regression'")


# The device names resolve_device accepts (cuda:N for any index N >= 0).
_DEVICE_FORMS = '"auto", "cpu", "cuda" or "cuda:N" (N = 0, 1, ...)'


def resolve_device(device: str) -> torch.device:
    """``"auto"`` → CUDA when present, else CPU; ``"cpu"``, ``"cuda"``, ``"cuda:N"`` as given.

    Anything else, and a CUDA device this machine does not have, raises
    :class:`~tmpc.errors.ConfigError` naming the device and the accepted forms.
    """
    if not isinstance(device, str):
        raise ConfigError(
            f"--device must be a string ({_DEVICE_FORMS}), got {type(device).__name__} {device!r}"
        )
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cpu":
        return torch.device("cpu")
    match = re.fullmatch(r"cuda(?::(\d+))?", device)
    if match is None:
        raise ConfigError(
            f"--device {device!r} is not a device tmpc trains on; use {_DEVICE_FORMS}"
        )
    if not torch.cuda.is_available():
        raise ConfigError(
            f"--device {device}: no CUDA device here (torch.cuda.is_available() is false, "
            f"torch {torch.__version__}); use --device cpu or auto"
        )
    count = torch.cuda.device_count()
    if match.group(1) is not None and int(match.group(1)) >= count:
        raise ConfigError(
            f"--device {device}: this machine has {count} CUDA device"
            f"{'' if count == 1 else 's'} (cuda:0 to cuda:{count - 1}); use one of them, "
            "cuda, cpu or auto"
        )
    return torch.device(device)


def prefit_linear(
    layer: nn.Linear,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    classification: bool,
    iterations: int = 200,
    l2: float = 1e-6,
) -> None:
    r"""Fit ``layer`` alone: logistic regression or least squares, ridge ``l2 ‖W‖²``.

    Classification minimises the mean binary cross-entropy of ``layer(x)``
    against ``y`` with full-batch L-BFGS; regression solves the ridge normal
    equations in float64.
    """
    if not classification:
        design = np.column_stack([x, np.ones(x.shape[0])])
        gram = design.T @ design + l2 * x.shape[0] * np.eye(design.shape[1])
        solution = np.linalg.solve(gram, design.T @ y)
        with torch.no_grad():
            layer.weight.copy_(torch.as_tensor(solution[:-1].T))
            layer.bias.copy_(torch.as_tensor(solution[-1]))
        return
    X = torch.as_tensor(x, dtype=torch.float32)
    Y = torch.as_tensor(y, dtype=torch.float32)
    optimizer = torch.optim.LBFGS(
        layer.parameters(), lr=1.0, max_iter=iterations, line_search_fn="strong_wolfe"
    )

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        value = nn.functional.binary_cross_entropy_with_logits(layer(X), Y)
        value = value + l2 * layer.weight.square().sum()
        value.backward()
        return value

    optimizer.step(closure)


def _validate(
    model: nn.Module, loss: LossFn, x: torch.Tensor, y: torch.Tensor, classification: bool
) -> tuple[float, float]:
    """``(mean loss, exact-set accuracy at logit 0 or nan)`` on ``(x, y)``."""
    model.eval()
    total, exact = 0.0, 0.0
    with torch.no_grad():
        for start in range(0, x.shape[0], 4096):
            part = slice(start, start + 4096)
            out = model(x[part])
            total += float(loss(out, y[part])) * (y[part].shape[0])
            if classification:
                exact += float(((out >= 0) == (y[part] > 0.5)).all(dim=1).sum())
    n = max(x.shape[0], 1)
    return total / n, exact / n if classification else float("nan")


def _epoch(
    model: nn.Module,
    loss: LossFn,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    order: torch.Tensor,
    batch_size: int,
) -> float:
    """One pass over ``(x, y)`` in ``order``; the mean training loss."""
    model.train()
    total = 0.0
    for first in range(0, x.shape[0], batch_size):
        batch = order[first : first + batch_size]
        optimizer.zero_grad(set_to_none=True)
        value = loss(model(x[batch]), y[batch])
        value.backward()
        optimizer.step()
        total += float(value.detach()) * batch.numel()
    return total / x.shape[0]


def _score(config: TrainConfig, loss: float, exact: float) -> tuple[float, float]:
    """Smaller is better: the validation loss, or minus the exact accuracy then the loss."""
    return (-exact, loss) if config.selection == "exact" else (loss, 0.0)


def fit(
    model: nn.Module,
    loss: LossFn,
    train: tuple[NDArray[np.float64], NDArray[np.float64]],
    validation: tuple[NDArray[np.float64], NDArray[np.float64]],
    config: TrainConfig,
    seed: int,
    device: str = "auto",
    progress: bool = True,
    label: str = "train",
    classification: bool = False,
) -> FitResult:
    """Train ``model`` in place on standardised inputs/targets; keep its best epoch.

    ``classification``: outputs are logits of 0/1 targets (Π^c), which also
    tracks the validation exact-set accuracy (and allows ``selection="exact"``).
    """
    if config.selection == "exact" and not classification:
        raise ConfigError("selection='exact' applies to the active-set classifier only")
    where = resolve_device(device)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    start = time.perf_counter()
    try:
        model.to(where)
        x, y = (torch.as_tensor(a, dtype=torch.float32, device=where) for a in train)
        xv, yv = (torch.as_tensor(a, dtype=torch.float32, device=where) for a in validation)
        optimizer = torch.optim.AdamW(
            model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=config.epochs, eta_min=0.05 * config.learning_rate
        )
        generator = torch.Generator().manual_seed(seed)
        result = FitResult(device=str(where), best_epoch=-1)
        initial = _score(config, *_validate(model, loss, xv, yv, classification))
        best = (initial, copy.deepcopy(model.state_dict()))
        bar = progress_bar(range(config.epochs), desc=label, quiet=not progress, leave=False)
        for epoch in bar:
            order = torch.randperm(x.shape[0], generator=generator).to(where)
            result.train_loss.append(_epoch(model, loss, optimizer, x, y, order, config.batch_size))
            schedule.step()
            value_loss, value_exact = _validate(model, loss, xv, yv, classification)
            result.validation_loss.append(value_loss)
            result.validation_exact.append(value_exact)
            bar.set_postfix(train=f"{result.train_loss[-1]:.4f}", val=f"{value_loss:.4f}")
            score = _score(config, value_loss, value_exact)
            if score < best[0]:
                best = (score, copy.deepcopy(model.state_dict()))
                result.best_epoch = epoch
            elif epoch - result.best_epoch >= config.patience:
                break
        model.load_state_dict(best[1])
        model.to("cpu").eval()
    finally:
        torch.set_num_threads(threads)
    result.seconds = time.perf_counter() - start
    return result
