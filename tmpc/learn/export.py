r"""Fused float64 weights of a trained :class:`TokenTransformer`, and their NumPy forward.

Export folds every affine step that does not need the data into its
neighbour, so that the deployed forward does the least work:

* the θ standardisation ``(θ - μ)/σ`` into each token's embedding
  (``W_t/σ_t``, ``b_t - W_t μ_t/σ_t``);
* each LayerNorm's gain and offset ``γ, β`` into the linear map after it
  (``(x̂ ⊙ γ + β) W^T + c = x̂ (γ ⊙ W^T) + (β W^T + c)``), leaving only the
  normalisation ``x̂ = (x - mean(x)) / sqrt(var(x) + ε)``;
* the attention scale ``1/sqrt(d_h)`` into the query weights;
* for Π^w the de-standardisation of z (``z = s ⊙ o + μ_z``) into the head;
* for the ``"rows"`` head the θ-independent row queries into one
  ``(H, m, d_h)`` constant;
* the unconstrained skip ``g ⊙ f̃(x)`` and the linear skip ``W x + c``
  into one affine map of raw θ (``skip_weight``, ``skip_bias``); with the
  coupling layer the linear skip alone is also kept (``linear_weight``,
  ``linear_bias``) for ``coupling_weight @ relu(ℓ)``.

The result is a flat ``dict`` of arrays (``deployed.npz`` in a checkpoint)
read by :class:`NumpyForward` (this module) and by the compiled kernel
(:mod:`tmpc.learn.deploy`), which must agree with the PyTorch model to 1e-5.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from tmpc.learn.features import ProblemSpec, Standardizer

__all__ = ["LAYER_NORM_EPS", "NumpyForward", "export_weights"]

FloatArray = NDArray[np.float64]
#: ε of every LayerNorm (PyTorch's default).
LAYER_NORM_EPS = 1e-5
HEAD_FLATTEN, HEAD_ROWS = 0, 1
OUTPUT_SIGMOID, OUTPUT_IDENTITY = 0, 1


def _np(tensor: Any) -> FloatArray:
    return np.asarray(tensor.detach().cpu().numpy(), dtype=np.float64)


def _fold_norm(norm: Any, weight: FloatArray, bias: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(Wᵀ scaled by γ, β Wᵀ + c)`` for ``linear(LN(x))``, ``weight`` of shape (out, in)."""
    gamma, beta = _np(norm.weight), _np(norm.bias)
    return gamma[:, None] * weight.T, beta @ weight.T + bias


def export_weights(
    model: Any,
    spec: ProblemSpec,
    theta_scaler: Standardizer,
    output_scaler: Standardizer | None = None,
) -> dict[str, FloatArray]:
    """The fused arrays of the module docstring.

    ``output_scaler`` given (Π^w): outputs are de-standardised z; omitted
    (Π^c): outputs are probabilities ``σ(logit)``.
    """
    config = model.config
    d, H, T = config.d_model, config.n_heads, spec.n_tokens
    dh = d // H
    index = spec.token_index()
    mask = index < spec.n_params
    safe = np.where(mask, index, 0)
    mu = np.where(mask, theta_scaler.mean[safe], 0.0)
    sigma = np.where(mask, theta_scaler.scale[safe], 1.0)
    W = _np(model.embedding.weight) * mask[..., None] / sigma[..., None]  # (T, L, d)
    arrays: dict[str, FloatArray] = {
        "token_index": index.astype(np.float64),
        "embed_weight": W,
        "embed_bias": _np(model.embedding.bias) - np.einsum("tl,tld->td", mu, W),
    }
    scale_q = np.concatenate([np.full(d, 1.0 / math.sqrt(dh)), np.ones(2 * d)])
    for i, block in enumerate(model.blocks):
        w, c = _fold_norm(block.norm1, _np(block.qkv.weight), _np(block.qkv.bias))
        arrays[f"l{i}_qkv_weight"], arrays[f"l{i}_qkv_bias"] = w * scale_q, c * scale_q
        arrays[f"l{i}_out_weight"] = _np(block.out.weight).T.copy()
        arrays[f"l{i}_out_bias"] = _np(block.out.bias)
        w, c = _fold_norm(block.norm2, _np(block.ff1.weight), _np(block.ff1.bias))
        arrays[f"l{i}_ff1_weight"], arrays[f"l{i}_ff1_bias"] = w, c
        arrays[f"l{i}_ff2_weight"] = _np(block.ff2.weight).T.copy()
        arrays[f"l{i}_ff2_bias"] = _np(block.ff2.bias)
    gamma, beta = _np(model.norm.weight), _np(model.norm.bias)
    if config.head == "rows":
        arrays.update(_export_rows_head(model.head, gamma, beta, H))
        head = HEAD_ROWS
    else:
        w = _np(model.head.weight)  # (n_out, T*d)
        arrays["head_weight"] = (np.tile(gamma, T)[:, None] * w.T).copy()
        arrays["head_bias"] = w @ np.tile(beta, T) + _np(model.head.bias)
        if output_scaler is not None:
            arrays["head_weight"] *= output_scaler.scale
            arrays["head_bias"] = arrays["head_bias"] * output_scaler.scale + output_scaler.mean
        head = HEAD_FLATTEN
    output = OUTPUT_SIGMOID if output_scaler is None else OUTPUT_IDENTITY
    n_out = spec.n_rows if output_scaler is None else spec.n_decision
    if config.unconstrained_skip or config.linear_skip:
        arrays.update(_export_skip(model, theta_scaler, output_scaler, n_out))
    if config.coupling:
        arrays.update(_export_coupling(model, theta_scaler))
    arrays["dims"] = np.array(
        [spec.n_params, T, spec.token_width, d, H, config.d_feedforward, config.n_layers,
         n_out, head, output, int(config.unconstrained_skip or config.linear_skip),
         int(config.coupling)],
        dtype=np.float64,
    )  # fmt: skip
    return {name: np.ascontiguousarray(value) for name, value in arrays.items()}


def _export_skip(
    model: Any, theta_scaler: Standardizer, output_scaler: Standardizer | None, n_out: int
) -> dict[str, FloatArray]:
    """``g ⊙ (A x + c) + W x + b``, ``x = (θ - μ)/σ``, as ``θ @ skip_weight + skip_bias``."""
    A, c = np.zeros((n_out, theta_scaler.mean.size)), np.zeros(n_out)
    if model.config.unconstrained_skip:
        gain = _np(model.skip_gain)
        A, c = gain[:, None] * _np(model.skip_matrix), gain * _np(model.skip_offset)
    if model.config.linear_skip:
        A, c = A + _np(model.linear.weight), c + _np(model.linear.bias)
    weight = A / theta_scaler.scale  # (n_out, d)
    bias = c - A @ (theta_scaler.mean / theta_scaler.scale)
    if output_scaler is not None:
        weight, bias = weight * output_scaler.scale[:, None], bias * output_scaler.scale
    return {"skip_weight": weight.T.copy(), "skip_bias": bias}


def _export_coupling(model: Any, theta_scaler: Standardizer) -> dict[str, FloatArray]:
    """``C relu(ℓ)``, ``ℓ = θ @ linear_weight + linear_bias`` (the linear skip on raw θ)."""
    W, c = _np(model.linear.weight), _np(model.linear.bias)
    return {
        "linear_weight": (W / theta_scaler.scale).T.copy(),
        "linear_bias": c - W @ (theta_scaler.mean / theta_scaler.scale),
        "coupling_weight": _np(model.coupling.weight).T.copy(),  # (in, out)
    }


def _export_rows_head(
    head: Any, gamma: FloatArray, beta: FloatArray, H: int
) -> dict[str, FloatArray]:
    rows = _np(head.row_queries())  # (m, d)
    m, d = rows.shape
    dh = d // H
    q = (rows @ _np(head.query.weight).T + _np(head.query.bias)) / math.sqrt(dh)
    kv_w = _np(head.key_value.weight)  # (2d, d) acting on LN_final(x)
    w = gamma[:, None] * kv_w.T
    c = beta @ kv_w.T + _np(head.key_value.bias)
    ff1_w, ff1_c = _fold_norm(head.norm, _np(head.ff1.weight), _np(head.ff1.bias))
    return {
        "rows_query": q.reshape(m, H, dh).transpose(1, 0, 2).copy(),  # (H, m, dh)
        "rows_kv_weight": w,
        "rows_kv_bias": c,
        "rows_base": rows,
        "rows_out_weight": _np(head.out.weight).T.copy(),
        "rows_out_bias": _np(head.out.bias),
        "rows_ff1_weight": ff1_w,
        "rows_ff1_bias": ff1_c,
        "rows_ff2_weight": _np(head.ff2.weight).reshape(-1),
        "rows_ff2_bias": _np(head.ff2.bias),
    }


def _normalize(x: FloatArray) -> FloatArray:
    centred = x - x.mean(axis=-1, keepdims=True)
    return centred / np.sqrt((centred * centred).mean(axis=-1, keepdims=True) + LAYER_NORM_EPS)


def _softmax_last(scores: FloatArray) -> FloatArray:
    e = np.exp(scores - scores.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


class NumpyForward:
    """The deployed forward in NumPy (float64): ``θ (k, d) → outputs (k, n_out)``.

    The reference implementation of the fused weights (and the fallback when
    the compiled kernel is not built); operation by operation the same as
    :class:`tmpc.learn.transformer.TokenTransformer` after :func:`export_weights`.
    """

    def __init__(self, weights: dict[str, FloatArray]) -> None:
        self.w = {k: np.asarray(v, dtype=np.float64) for k, v in weights.items()}
        dims = self.w["dims"].astype(int)
        self.n_params, self.T, _, self.d, self.H, _, self.n_layers = dims[:7]
        self.n_out, self.head, self.output, self.skip, self.coupling = dims[7:]
        self.index = self.w["token_index"].astype(np.int64)

    def __call__(self, theta: FloatArray) -> FloatArray:
        w, k, T, d, H = self.w, theta.shape[0], self.T, self.d, self.H
        padded = np.concatenate([theta, np.zeros((k, 1))], axis=1)[:, self.index]  # (k, T, L)
        x = np.einsum("ktl,tld->ktd", padded, w["embed_weight"]) + w["embed_bias"]
        for i in range(self.n_layers):
            qkv = _normalize(x) @ w[f"l{i}_qkv_weight"] + w[f"l{i}_qkv_bias"]
            qkv = qkv.reshape(k, T, 3, H, d // H).transpose(2, 0, 3, 1, 4)
            attention = _softmax_last(qkv[0] @ qkv[1].transpose(0, 1, 3, 2))
            attended = (attention @ qkv[2]).transpose(0, 2, 1, 3).reshape(k, T, d)
            x = x + attended @ w[f"l{i}_out_weight"] + w[f"l{i}_out_bias"]
            hidden = np.maximum(_normalize(x) @ w[f"l{i}_ff1_weight"] + w[f"l{i}_ff1_bias"], 0)
            x = x + hidden @ w[f"l{i}_ff2_weight"] + w[f"l{i}_ff2_bias"]
        encoded = _normalize(x)
        if self.head == HEAD_ROWS:
            out = self._rows_head(encoded)
        else:
            out = encoded.reshape(k, T * d) @ w["head_weight"] + w["head_bias"]
        if self.skip:
            out = out + theta @ w["skip_weight"] + w["skip_bias"]
        if self.coupling:
            linear = theta @ w["linear_weight"] + w["linear_bias"]
            out = out + np.maximum(linear, 0.0) @ w["coupling_weight"]
        if self.output == OUTPUT_SIGMOID:
            return np.asarray(expit(out))
        return out

    def _rows_head(self, encoded: FloatArray) -> FloatArray:
        w, k, T, d, H = self.w, encoded.shape[0], self.T, self.d, self.H
        kv = (encoded @ w["rows_kv_weight"] + w["rows_kv_bias"]).reshape(k, T, 2, H, d // H)
        kv = kv.transpose(2, 0, 3, 1, 4)  # (2, k, H, T, dh)
        attention = _softmax_last(w["rows_query"][None] @ kv[0].transpose(0, 1, 3, 2))
        m = w["rows_base"].shape[0]
        context = (attention @ kv[1]).transpose(0, 2, 1, 3).reshape(k, m, d)
        x = w["rows_base"] + context @ w["rows_out_weight"] + w["rows_out_bias"]
        hidden = np.maximum(_normalize(x) @ w["rows_ff1_weight"] + w["rows_ff1_bias"], 0)
        return hidden @ w["rows_ff2_weight"] + w["rows_ff2_bias"]
