r"""Deployed predictors for the execution loop, and :func:`load_predictor`.

The pipeline calls ``predictor.predict(θ)`` once per MPC step, so the whole
call must be cheap, not only the arithmetic. The deployed transformer runs
the fused float64 weights of :mod:`tmpc.learn.export` through one of two
backends (``backend=``):

* ``"compiled"`` — the C++ extension ``tmpc.learn._forward``
  (``forward_ext.cpp``, built by ``pip install -e .``): one call from Python
  checks θ's shape and finiteness, runs Π^c and Π^w and returns
  ``(probabilities, warm start)``; no allocation but the two outputs;
* ``"numpy"`` — :class:`~tmpc.learn.export.NumpyForward`, the same
  operations in NumPy (the fallback when the extension is not built).

``"auto"`` (default) picks the compiled one when it imports. Why compiled:
``tmpc bench inference --backends`` times PyTorch eager, TorchScript, ONNX
Runtime, NumPy and the extension on each robot's Π^c, from raw θ to
probabilities at batch 1 on one thread. One run on the project's 2-core Xeon
(median µs, upkie / crazyflie / atlas): PyTorch 223 / 237 / 271, TorchScript
92 / 100 / 119, ONNX Runtime 45 / 51 / 70, NumPy 94 / 109 / 147, compiled
5.6 / 17 / 41. At batch 1 the interpreters' per-operation overhead (about a
microsecond per tensor operation, some 60 of them for two encoder blocks)
dominates a forward of a few ten thousand multiply-adds; the extension also
does the checks and both networks in one call from Python.

Baselines run their scikit-learn estimator (slow at batch 1: they are
reference points for accuracy, not deployment candidates).
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import CheckpointError, ConfigError, InvalidParameterError
from tmpc.learn.checkpoint import load_arrays, read_model_json
from tmpc.learn.export import NumpyForward
from tmpc.learn.features import ProblemSpec, Standardizer
from tmpc.learn.predictor import Predictor

__all__ = [
    "BACKENDS",
    "BaselinePredictor",
    "ConstantPredictor",
    "TransformerPredictor",
    "compiled_available",
    "load_pipeline_parts",
    "load_predictor",
    "load_torch_model",
    "rebuild_robot",
]

FloatArray = NDArray[np.float64]
BACKENDS = ("auto", "compiled", "numpy")


def compiled_available() -> bool:
    """True when the extension ``tmpc.learn._forward`` is built."""
    try:
        import tmpc.learn._forward  # noqa: F401
    except ImportError:
        return False
    return True


class _Kernel:
    """One fused network behind ``single(θ) -> out | None`` and ``batch(Θ) -> out | None``."""

    def __init__(self, weights: dict[str, FloatArray], backend: str) -> None:
        if backend == "auto":
            backend = "compiled" if compiled_available() else "numpy"
        if backend == "compiled":
            import tmpc.learn._forward as _forward

            try:
                self.native: Any = _forward.Forward(weights)
            except ValueError as error:
                raise CheckpointError(f"deployed weights are inconsistent: {error}") from error
        elif backend == "numpy":
            self.native = None
            self.numpy = NumpyForward(weights)
        else:
            raise ConfigError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        self.backend = backend
        self.n_params = int(weights["dims"][0])
        self.n_outputs = int(weights["dims"][7])

    def single(self, theta: ArrayLike) -> FloatArray | None:
        if self.native is not None:
            import tmpc.learn._forward as _forward

            return _forward.predict(self.native, theta)
        array = np.asarray(theta, dtype=float)
        if array.shape != (self.n_params,) or not np.isfinite(array).all():
            return None
        return self.numpy(array[None])[0]

    def batch(self, theta: FloatArray) -> FloatArray:
        if self.native is not None:
            import tmpc.learn._forward as _forward

            return _forward.predict_batch(self.native, theta)
        return self.numpy(theta)


class TransformerPredictor(Predictor):
    """The deployed Π^c, with Π^w as its warm start when given.

    Parameters
    ----------
    spec:
        The problem the model was trained on.
    classifier:
        Fused weights of Π^c (``None``: every row kept, probability 1, as for
        a warm-start-only predictor).
    threshold:
        Decision threshold (the coverage threshold of the checkpoint).
    warm_start:
        Fused weights of Π^w, or ``None``.
    backend:
        ``"auto"``, ``"compiled"`` or ``"numpy"`` (module docstring).
    name:
        Predictor name.
    """

    def __init__(
        self,
        spec: ProblemSpec,
        classifier: dict[str, FloatArray] | None,
        threshold: float,
        warm_start: dict[str, FloatArray] | None = None,
        backend: str = "auto",
        name: str = "transformer",
    ) -> None:
        self.name = name
        self.spec = spec
        self.n_params, self.n_rows = spec.n_params, spec.n_rows
        self.threshold = float(threshold)
        self._c = None if classifier is None else _Kernel(classifier, backend)
        self._w = None if warm_start is None else _Kernel(warm_start, backend)
        for kernel, size in ((self._c, spec.n_rows), (self._w, spec.n_decision)):
            if kernel is not None and (kernel.n_params, kernel.n_outputs) != (spec.n_params, size):
                raise CheckpointError(
                    f"{name}: deployed weights map {kernel.n_params} → {kernel.n_outputs}, "
                    f"the problem needs {spec.n_params} → {size}; retrain the model"
                )
        self._ones = np.ones(spec.n_rows)
        kernels = [k for k in (self._c, self._w) if k is not None]
        self.backend = kernels[0].backend if kernels else "numpy"
        self._fast = self._make_fast()

    def _make_fast(self) -> Any:
        c, w = self._c, self._w
        if c is not None and w is not None and c.native is not None and w.native is not None:
            from tmpc.learn._forward import predict_pair

            cn, wn = c.native, w.native
            return lambda theta: predict_pair(cn, wn, theta)
        if c is not None and w is None:
            single = c.single
            return lambda theta: None if (p := single(theta)) is None else (p, None)

        def general(theta: ArrayLike) -> tuple[FloatArray, FloatArray | None] | None:
            p = self._ones if c is None else c.single(theta)
            z = None if w is None else w.single(theta)
            if p is None or (w is not None and z is None):
                return None
            return (p.copy() if c is None else p), z

        return general

    @property
    def has_warm_start(self) -> bool:
        """True when Π^w provides warm starts."""
        return self._w is not None

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        try:
            out = self._fast(theta)
        except (TypeError, ValueError):  # not convertible to a float array
            out = None
        if out is None:
            self._raise_for(theta)
        return out

    def _raise_for(self, theta: ArrayLike) -> None:
        self.spec.check_theta(theta, self.name)
        raise InvalidParameterError(
            f"{self.name}: predict takes one θ of shape ({self.n_params},), got "
            f"{np.shape(theta)}; use predict_batch for a batch"
        )

    def predict_batch(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        x = self.spec.check_theta(theta, self.name)
        p = np.ones((x.shape[0], self.n_rows)) if self._c is None else self._c.batch(x)
        return p, None if self._w is None else self._w.batch(x)


class BaselinePredictor(Predictor):
    """A scikit-learn baseline (or a naive predictor) behind the Predictor interface."""

    def __init__(
        self, spec: ProblemSpec, fitted: Any, scaler: Standardizer, threshold: float, name: str
    ) -> None:
        self.name, self.spec, self.fitted, self.scaler = name, spec, fitted, scaler
        single_threaded(fitted.estimator)
        self.n_params, self.n_rows = spec.n_params, spec.n_rows
        self.threshold = float(threshold)

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        x = self.spec.check_theta(theta, self.name)
        if np.ndim(theta) != 1:
            raise InvalidParameterError(f"{self.name}: predict takes one θ of shape (d,)")
        return self.fitted.scores(self.scaler.transform(x))[0], None

    def predict_batch(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        x = self.spec.check_theta(theta, self.name)
        return self.fitted.scores(self.scaler.transform(x)), None


class ConstantPredictor(Predictor):
    """A naive predictor: the same scores for every θ (``all_inactive``, ``most_frequent``)."""

    def __init__(self, spec: ProblemSpec, constant: ArrayLike, threshold: float, name: str) -> None:
        self.name, self.spec = name, spec
        self.n_params, self.n_rows = spec.n_params, spec.n_rows
        self.constant = np.asarray(constant, dtype=float)
        self.threshold = float(threshold)

    def predict(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        x = self.spec.check_theta(theta, self.name)
        if x.shape[0] != 1 or np.ndim(theta) != 1:
            raise InvalidParameterError(f"{self.name}: predict takes one θ of shape (d,)")
        return self.constant.copy(), None

    def predict_batch(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        x = self.spec.check_theta(theta, self.name)
        return np.tile(self.constant, (x.shape[0], 1)), None


def single_threaded(estimator: Any) -> None:
    """Set ``n_jobs = 1`` on a scikit-learn estimator and its sub-estimators.

    A multi-output or forest estimator fitted with ``n_jobs > 1`` would start
    a joblib pool on *every* prediction (milliseconds at batch 1).
    """
    for part in [estimator, *getattr(estimator, "estimators_", [])]:
        if hasattr(part, "n_jobs"):
            part.n_jobs = 1


def _model_folder(path: Path) -> Path:
    if not (path / "model.json").exists() and (path / "transformer" / "model.json").exists():
        return path / "transformer"
    return path


def load_predictor(
    path: Path | str,
    robot_name: str | None = None,
    *,
    warm_start: bool = True,
    backend: str = "auto",
) -> Predictor:
    """The predictor saved in a model folder (or ``<robot folder>/transformer``).

    A transformer folder gets the sibling ``warmstart`` folder's Π^w as its
    warm start when ``warm_start`` and it exists. Raises
    :class:`~tmpc.errors.CheckpointError` for a checkpoint of another robot
    than ``robot_name`` or a corrupt file.
    """
    folder = _model_folder(Path(path))
    meta = read_model_json(folder, robot_name)
    spec = ProblemSpec.from_dict(meta["spec"])
    kind, name = meta["kind"], meta["name"]
    threshold = float(meta.get("threshold", 0.5))
    if kind in ("transformer", "warmstart"):
        weights = load_arrays(folder / "deployed.npz")
        if kind == "warmstart":
            return TransformerPredictor(spec, None, threshold, weights, backend, name)
        warm = None
        sibling = folder.parent / "warmstart"
        if warm_start and (sibling / "model.json").exists():
            warm_meta = read_model_json(sibling, meta["robot"])
            if warm_meta["kind"] != "warmstart" or warm_meta["spec"] != meta["spec"]:
                raise CheckpointError(
                    f"{sibling} is not a warm-start model of the same problem as {folder}; "
                    "retrain both with `tmpc train --model all`"
                )
            warm = load_arrays(sibling / "deployed.npz")
        return TransformerPredictor(spec, weights, threshold, warm, backend, name)
    scaler = Standardizer.from_arrays(load_arrays(folder / "scalers.npz"), "theta")
    if kind == "naive":
        constant = load_arrays(folder / "naive.npz")["constant"]
        return ConstantPredictor(spec, constant, threshold, name)
    if kind == "baseline":
        try:
            with (folder / "estimator.pkl").open("rb") as handle:
                fitted = pickle.load(handle)
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as error:
            raise CheckpointError(f"{folder}/estimator.pkl cannot be read ({error})") from error
        return BaselinePredictor(spec, fitted, scaler, threshold, name)
    raise CheckpointError(f"{folder}: unknown model kind {kind!r}; retrain the model")


def load_torch_model(path: Path | str, robot_name: str | None = None) -> tuple[Any, dict]:
    """``(TokenTransformer in eval mode, model.json)`` of a transformer folder."""
    import torch

    from tmpc.config import from_dict
    from tmpc.learn.transformer import TokenTransformer, TransformerConfig

    folder = Path(path)
    meta = read_model_json(folder, robot_name)
    if meta["kind"] not in ("transformer", "warmstart"):
        raise CheckpointError(f"{folder} holds a {meta['kind']} model, not a transformer")
    spec = ProblemSpec.from_dict(meta["spec"])
    config = from_dict(TransformerConfig, meta["model_config"])
    n_out = spec.n_rows if meta["kind"] == "transformer" else spec.n_decision
    model = TokenTransformer(spec, config, n_out)
    try:
        state = torch.load(folder / "weights.pt", map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except (RuntimeError, pickle.UnpicklingError, EOFError) as error:
        raise CheckpointError(f"{folder}/weights.pt cannot be loaded ({error})") from error
    return model.eval(), meta


def rebuild_robot(meta: dict[str, Any]) -> Any:
    """The robot a checkpoint was trained for, checked against its stored problem shape."""
    from tmpc.datasets.spec import RobotSpec

    spec = ProblemSpec.from_dict(meta["spec"])
    name = str(meta.get("robot_spec") or meta["robot"])
    robot = RobotSpec(name, dict(meta.get("robot_overrides") or {})).build()
    shape = (robot.qp.n_params, robot.qp.m, robot.qp.n)
    if robot.name != meta["robot"] or shape != (spec.n_params, spec.n_rows, spec.n_decision):
        raise CheckpointError(
            f"the checkpoint was trained for {meta['robot']} with (d, m, n) = "
            f"{(spec.n_params, spec.n_rows, spec.n_decision)}, but rebuilding it gives "
            f"{robot.name} with {shape}; the robot's code or config changed: retrain"
        )
    return robot


def load_pipeline_parts(
    model_dir: Path | str,
    robot_name: str | None = None,
    *,
    warm_start: bool = True,
    backend: str = "auto",
) -> tuple[Any, Predictor]:
    """``(robot, predictor)`` of a ``tmpc train --out`` folder.

    Π^c, with Π^w as its warm start when present and ``warm_start`` (a
    pipeline whose backend ignores primal starts skips Π^w's forward pass).
    """
    folder = _model_folder(Path(model_dir))
    predictor = load_predictor(folder, robot_name, warm_start=warm_start, backend=backend)
    return rebuild_robot(read_model_json(folder)), predictor
