"""Runtimes a trained Π^c could be deployed with, for ``tmpc bench inference --backends``.

Each candidate is a pair of callables from raw θ (``(d,)`` / ``(k, d)``
NumPy) to probabilities, doing the whole job (standardise, forward, sigmoid,
back to NumPy):

* ``torch`` — the trained ``TokenTransformer``, eager, ``inference_mode``;
* ``torchscript`` — ``torch.jit.trace`` + ``freeze`` + ``optimize_for_inference``;
* ``onnxruntime`` — exported with ``torch.onnx.export`` (needs the ``onnx``
  package; skipped otherwise), one-thread session;
* ``numpy`` / ``compiled`` — the two backends of :mod:`tmpc.learn.deploy`.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import expit

from tmpc.learn.checkpoint import load_arrays

__all__ = ["candidates"]

Candidate = tuple[str, Callable[[Any], Any], Callable[[Any], Any]]


def _torch_candidates(model: Any, mean: np.ndarray, scale: np.ndarray) -> list[Candidate]:
    import torch

    mean32, inv32 = mean.astype(np.float32), (1.0 / scale).astype(np.float32)

    def wrap(forward: Callable[[Any], Any]) -> tuple[Callable[[Any], Any], Callable[[Any], Any]]:
        def single(theta: np.ndarray) -> np.ndarray:
            x = torch.from_numpy(((theta - mean32) * inv32).astype(np.float32)[None])
            with torch.inference_mode():
                return torch.sigmoid(forward(x))[0].numpy()

        def batch(theta: np.ndarray) -> np.ndarray:
            x = torch.from_numpy(((theta - mean32) * inv32).astype(np.float32))
            with torch.inference_mode():
                return torch.sigmoid(forward(x)).numpy()

        return single, batch

    example = torch.zeros(1, mean.size)
    with torch.no_grad():
        traced = torch.jit.trace(model, example, check_trace=False)
        scripted = torch.jit.optimize_for_inference(torch.jit.freeze(traced.eval()))
    return [("torch", *wrap(model)), ("torchscript", *wrap(scripted))]


def _onnx_candidate(model: Any, mean: np.ndarray, scale: np.ndarray) -> list[Candidate]:
    try:
        import onnx  # noqa: F401  (the exporter needs it)
        import onnxruntime as ort
        import torch
    except ImportError:
        return []
    buffer = io.BytesIO()
    torch.onnx.export(
        model,
        (torch.zeros(1, mean.size),),
        buffer,  # type: ignore[arg-type]
        dynamo=False,
        input_names=["theta"],
        output_names=["logits"],
        dynamic_axes={"theta": {0: "batch"}, "logits": {0: "batch"}},
    )
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    session = ort.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])
    mean32, inv32 = mean.astype(np.float32), (1.0 / scale).astype(np.float32)

    def batch(theta: np.ndarray) -> np.ndarray:
        x = ((np.atleast_2d(theta) - mean32) * inv32).astype(np.float32)
        logits = session.run(None, {"theta": x})[0]
        return expit(logits)

    return [("onnxruntime", lambda theta: batch(theta)[0], batch)]


def candidates(folder: Path) -> list[Candidate]:
    """The candidates of the module docstring for the Π^c saved in ``folder``."""
    import warnings

    from tmpc.learn.deploy import compiled_available, load_torch_model
    from tmpc.learn.export import NumpyForward

    model, _ = load_torch_model(folder)
    scalers = load_arrays(folder / "scalers.npz")
    mean, scale = scalers["theta_mean"], scalers["theta_scale"]
    weights = load_arrays(folder / "deployed.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found = _torch_candidates(model, mean, scale) + _onnx_candidate(model, mean, scale)
    numpy_forward = NumpyForward(weights)
    found.append(("numpy", lambda t: numpy_forward(t[None])[0], numpy_forward))
    if compiled_available():
        import tmpc.learn._forward as _forward

        native = _forward.Forward(weights)
        found.append(
            (
                "compiled",
                lambda t: _forward.predict(native, t),
                lambda t: _forward.predict_batch(native, t),
            )
        )
    return found
