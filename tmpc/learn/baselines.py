r"""The paper's baselines (its Fig. 6) and two naive predictors, fitted fairly.

Every baseline sees the same standardised θ and the same split as Π^c, and
returns a probability-like score per row so that the same coverage-targeted
threshold can be chosen on the validation split.

Multi-label handling: rows that are never (always) active in the training
split get the constant score 0 (1) — for gradient boosting also rows active
(inactive) in a single training instance, whose stratified early-stopping
split is impossible: they score their training rate; the others are the
outputs of

========  ==================================================  =========================
name      estimator                                           multi-label
========  ==================================================  =========================
``mlp``   ``MLPClassifier`` (ReLU, Adam, early stopping)        native (sigmoid outputs)
``rf``    ``RandomForestClassifier`` (100 trees)                native multi-output
``gb``    ``HistGradientBoostingClassifier`` (early stopping)   ``MultiOutputClassifier``
``svm``   ``SVC`` (RBF kernel), score ``σ(decision)``           ``MultiOutputClassifier``
``lr``    ``LogisticRegression`` (L2, lbfgs)                    ``MultiOutputClassifier``
========  ==================================================  =========================

Tuning: each baseline tries the small grid of :data:`GRIDS` and keeps the
setting with the best validation exact-set accuracy at threshold 0.5 (ties:
the best validation row accuracy). Gradient boosting and the MLP also stop
early on an internal 10 % of the training split. The RBF SVM fits on at most
``svm_max_train`` training instances (a seeded subsample: its cost grows
quadratically), the others on the whole training split.

Naive predictors: ``all_inactive`` (score 0 everywhere: the unconstrained QP)
and ``most_frequent`` (the most frequent training active set, as 0/1 scores).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from tmpc.errors import ConfigError
from tmpc.learn.metrics import active_set_metrics

__all__ = ["BASELINES", "GRIDS", "NAIVE", "BaselineConfig", "FittedBaseline", "fit_baseline"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The learned baselines of the paper's Fig. 6.
BASELINES = ("mlp", "rf", "gb", "svm", "lr")
#: The naive predictors.
NAIVE = ("all_inactive", "most_frequent")

#: The hyper-parameter grid searched per baseline (validation exact accuracy).
GRIDS: dict[str, dict[str, list[Any]]] = {
    "mlp": {"hidden_layer_sizes": [(128, 128), (256, 256)], "alpha": [1e-4]},
    "rf": {"max_features": ["sqrt", 0.5], "min_samples_leaf": [1]},
    "gb": {"learning_rate": [0.1], "max_leaf_nodes": [31]},
    "svm": {"C": [1.0, 10.0, 100.0]},
    "lr": {"C": [1.0, 10.0, 100.0, 1000.0]},
}


@dataclass(frozen=True)
class BaselineConfig:
    """Budget of the baselines.

    Attributes
    ----------
    svm_max_train:
        Training instances the RBF SVM fits on at most (seeded subsample).
    jobs:
        Parallel jobs of the forest and of ``MultiOutputClassifier``.
    """

    svm_max_train: int = 3000
    jobs: int = 2


def _estimator(name: str, params: dict[str, Any], seed: int, jobs: int) -> Any:
    from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.multioutput import MultiOutputClassifier
    from sklearn.neural_network import MLPClassifier
    from sklearn.svm import SVC

    if name == "mlp":
        return MLPClassifier(
            max_iter=300, early_stopping=True, n_iter_no_change=15, random_state=seed, **params
        )
    if name == "rf":
        return RandomForestClassifier(n_estimators=100, n_jobs=jobs, random_state=seed, **params)
    if name == "gb":
        single = HistGradientBoostingClassifier(
            max_iter=200, early_stopping=True, n_iter_no_change=10, random_state=seed, **params
        )
        return MultiOutputClassifier(single, n_jobs=jobs)
    if name == "svm":
        return MultiOutputClassifier(SVC(kernel="rbf", gamma="scale", **params), n_jobs=jobs)
    if name == "lr":
        return MultiOutputClassifier(LogisticRegression(max_iter=2000, **params), n_jobs=jobs)
    raise ConfigError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")


@dataclass
class FittedBaseline:
    """A fitted baseline: scores in ``[0, 1]`` per row from standardised θ.

    Attributes
    ----------
    name:
        One of :data:`BASELINES` or :data:`NAIVE`.
    columns:
        Rows with a learned score (the others are constant).
    constant:
        ``(m,)`` score of every row (used where not in ``columns``).
    estimator:
        The fitted scikit-learn estimator (``None`` for the naive ones).
    params:
        The grid point that was kept.
    search:
        Validation metrics of every grid point tried, with fit seconds.
    """

    name: str
    columns: NDArray[np.int64]
    constant: FloatArray
    estimator: Any
    params: dict[str, Any]
    search: list[dict[str, Any]]

    def scores(self, x: FloatArray) -> FloatArray:
        """``(N, m)`` probability-like scores for standardised θ ``(N, d)``."""
        out = np.tile(self.constant, (x.shape[0], 1))
        if self.estimator is None or self.columns.size == 0:
            return out
        out[:, self.columns] = _learned_scores(self.name, self.estimator, x)
        return out


def _learned_scores(name: str, estimator: Any, x: FloatArray) -> FloatArray:
    if name == "mlp":
        return np.asarray(estimator.predict_proba(x), dtype=float)
    if name == "svm":
        decisions = np.column_stack([e.decision_function(x) for e in estimator.estimators_])
        return np.asarray(expit(decisions))
    if name == "lr":  # predict_proba of each binary model, σ(x wᵀ + b), as one matrix product
        weight = np.vstack([e.coef_ for e in estimator.estimators_])
        bias = np.concatenate([e.intercept_ for e in estimator.estimators_])
        return np.asarray(expit(x @ weight.T + bias))
    probabilities = estimator.predict_proba(x)  # list of (N, 2), classes [False, True]
    return np.column_stack([p[:, 1] for p in probabilities])


def _learned_columns(active: BoolArray, min_count: int) -> tuple[NDArray[np.int64], FloatArray]:
    """Rows with at least ``min_count`` active and inactive instances; training rates."""
    positives = active.sum(axis=0)
    negatives = active.shape[0] - positives
    columns = np.flatnonzero((positives >= min_count) & (negatives >= min_count))
    return columns, positives / max(active.shape[0], 1)


def _naive(name: str, active: BoolArray) -> FittedBaseline:
    m = active.shape[1]
    if name == "all_inactive":
        constant = np.zeros(m)
    else:
        sets, counts = np.unique(active, axis=0, return_counts=True)
        constant = sets[int(np.argmax(counts))].astype(float)
    return FittedBaseline(name, np.zeros(0, dtype=np.int64), constant, None, {}, [])


def fit_baseline(
    name: str,
    train: tuple[FloatArray, BoolArray],
    validation: tuple[FloatArray, BoolArray],
    seed: int,
    config: BaselineConfig | None = None,
) -> FittedBaseline:
    """Fit baseline ``name`` on standardised ``train = (x, active)``, tuned on ``validation``."""
    config = config or BaselineConfig()
    x, active = train
    if name in NAIVE:
        return _naive(name, active)
    if name not in BASELINES:
        raise ConfigError(
            f"unknown baseline {name!r}; choose one of {', '.join(BASELINES + NAIVE)}"
        )
    if name == "svm" and x.shape[0] > config.svm_max_train:
        keep = np.sort(np.random.default_rng(seed).permutation(x.shape[0])[: config.svm_max_train])
        x, active = x[keep], active[keep]
    columns, constant = _learned_columns(active, 2 if name == "gb" else 1)
    grid = GRIDS[name]
    best: tuple[tuple[float, float], FittedBaseline] | None = None
    search: list[dict[str, Any]] = []
    for values in itertools.product(*grid.values()):
        params = dict(zip(grid, values, strict=True))
        start = time.perf_counter()
        estimator = _estimator(name, params, seed, config.jobs)
        if columns.size:
            estimator.fit(x, active[:, columns])
        model = FittedBaseline(name, columns, constant, estimator, params, search)
        scores = model.scores(validation[0])
        metrics = active_set_metrics(validation[1], scores >= 0.5)
        search.append({**params, **metrics, "fit_seconds": time.perf_counter() - start})
        key = (metrics["exact_accuracy"], metrics["row_accuracy"])
        if best is None or key > best[0]:
            best = (key, model)
    assert best is not None
    from tmpc.learn.deploy import single_threaded

    single_threaded(best[1].estimator)  # prediction at batch 1 must not start a joblib pool
    return best[1]
