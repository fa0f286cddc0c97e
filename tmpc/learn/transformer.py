r"""Π^c and Π^w: transformers that attend over the structure of θ.

Tokens
------
θ is split into the tokens of :attr:`ProblemSpec.tokens` (``robot.layout``):
each token is a group of entries that mean one thing (the initial position,
one joint's ``(q_j, v_j)``, one reference step). Token ``t`` with entries
``θ_t ∈ R^{L_t}`` (standardised) is embedded by its **own** linear map

.. math::  e_t = W_t\,θ_t + b_t \in R^{d},

because tokens differ in size and meaning (a shared map would have to be told
which token it reads); the per-token bias ``b_t`` plays the part of a learned
type/position embedding. The official TransformerMPC code feeds the whole θ as
a single token, for which self-attention is the identity mixing; here the
encoder attends over ``T`` tokens.

Encoder
-------
``n_layers`` pre-norm blocks ``x ← x + MHA(LN(x))``, ``x ← x + FFN(LN(x))``
with ``FFN(x) = W_2\,relu(W_1 x + c_1) + c_2`` and multi-head attention

.. math::  \mathrm{softmax}\big(Q_h K_h^\top / \sqrt{d_h}\big) V_h

over the tokens, then a final LayerNorm. The blocks are written out (rather
than ``torch.nn.TransformerEncoder``) so that the deployed forward of
:mod:`tmpc.learn.deploy` mirrors them operation by operation.

Heads
-----
* ``"flatten"`` (default): the ``T × d`` encoding, flattened, goes through one
  linear map to one output per constraint row (Π^c: a logit; Π^w: a
  standardised entry of z*).
* ``"rows"`` (Π^c only): one query per row built from its
  :class:`~tmpc.qp.rows.RowMetadata` (learned embeddings of its stage, quantity
  and side) cross-attends to the parameter tokens; a small MLP per row gives
  its logit. It shares weights across rows, at ``m`` times the attention cost.

Unconstrained skip
------------------
With ``unconstrained_skip`` each output ``i`` also receives ``g_i f̃_i(θ)``, a
learned gain times a standardised affine feature of θ that the QP itself
defines (:func:`tmpc.learn.features.unconstrained_maps`): for Π^c the slack
``s_i(θ) = h_i(θ) - G_i z_u(θ)`` of row ``i`` at the unconstrained optimum
``z_u`` (negative: the row is violated without it, a strong sign it is
active), for Π^w the unconstrained optimum ``z_u(θ)`` itself (the network
learns the correction). Being affine in θ it adds no information a linear
model of θ could not compute; it is a prior on *where* to look, worth
``m`` (or ``n``) parameters.

With ``linear_skip`` the outputs also get a learned affine map
``W x + c`` of standardised θ: a "wide and deep" output. The trainer first
fits it alone (logistic regression for Π^c, least squares for Π^w, with the
head's last layer initialised at zero so that the model *is* that linear
model), then trains everything: the encoder learns the nonlinear remainder,
and early stopping on the validation loss never returns a model worse than
the linear one. (For Atlas most of the active set is linear in θ: logistic
regression alone reaches 92 % exact accuracy.) The affine map subsumes the
unconstrained skip. With ``coupling`` the outputs also get ``C relu(ℓ)``,
``ℓ`` the linear skip's output and ``C`` a learned ``m × m`` matrix (zero at
start): rows the linear model finds violated shift the others, as one step
of a dual (Jacobi) iteration would.

Which options each robot uses by default, and why, is in
:data:`tmpc.learn.training.suite.ROBOT_DEFAULTS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np
import torch
from torch import nn

from tmpc.errors import ConfigError
from tmpc.learn.features import AffineMap, ProblemSpec

__all__ = ["TokenTransformer", "TransformerConfig"]


@dataclass(frozen=True)
class TransformerConfig:
    """Architecture of Π^c / Π^w.

    Attributes
    ----------
    d_model:
        Width ``d`` of a token's embedding.
    n_heads:
        Attention heads (``d_model`` must be a multiple).
    n_layers:
        Encoder blocks.
    d_feedforward:
        Hidden width of each block's feed-forward network.
    dropout:
        Dropout probability in training (0 disables it).
    head:
        ``"flatten"`` or ``"rows"`` (see the module docstring).
    unconstrained_skip:
        Add the learned multiple of the unconstrained slack (Π^c) or
        solution (Π^w) to the outputs (see the module docstring).
    linear_skip:
        Add a learned affine map of θ to the outputs (see the module docstring).
    coupling:
        With ``linear_skip``: add ``C relu(ℓ)`` (``ℓ`` the linear skip's output,
        ``C`` a learned ``m × m`` matrix, zero at start) to the outputs (see
        the module docstring).
    """

    d_model: int = 32
    n_heads: int = 4
    n_layers: int = 2
    d_feedforward: int = 64
    dropout: float = 0.1
    head: Literal["flatten", "rows"] = "flatten"
    unconstrained_skip: bool = False
    linear_skip: bool = False
    coupling: bool = False

    def __post_init__(self) -> None:
        if min(self.d_model, self.n_heads, self.n_layers, self.d_feedforward) <= 0:
            raise ConfigError("TransformerConfig: widths, heads and layers must be positive")
        if self.d_model % self.n_heads:
            raise ConfigError(
                f"TransformerConfig: d_model={self.d_model} is not a multiple of "
                f"n_heads={self.n_heads}"
            )
        if self.coupling and not self.linear_skip:
            raise ConfigError("TransformerConfig.coupling needs linear_skip")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"TransformerConfig.dropout must be in [0, 1), got {self.dropout}")


class TokenEmbedding(nn.Module):
    """``e_t = W_t θ_t + b_t`` per token (zero-padded to the widest token)."""

    index: torch.Tensor
    mask: torch.Tensor

    def __init__(self, spec: ProblemSpec, d_model: int) -> None:
        super().__init__()
        T, L = spec.n_tokens, spec.token_width
        self.register_buffer("index", torch.as_tensor(spec.token_index()), persistent=False)
        mask = self.index < spec.n_params
        self.register_buffer("mask", mask.unsqueeze(-1).to(torch.float32), persistent=False)
        widths = mask.sum(dim=1, keepdim=True).clamp(min=1).unsqueeze(-1)
        bound = 1.0 / torch.sqrt(widths.to(torch.float32))
        self.weight = nn.Parameter((torch.rand(T, L, d_model) * 2 - 1) * bound * self.mask)
        self.bias = nn.Parameter(torch.randn(T, d_model) * 0.02)

    def forward(self, theta: torch.Tensor) -> torch.Tensor:
        padded = torch.cat([theta, theta.new_zeros(theta.shape[0], 1)], dim=1)
        tokens = padded[:, self.index]  # (B, T, L)
        return torch.einsum("btl,tld->btd", tokens, self.weight * self.mask) + self.bias


class Block(nn.Module):
    """One pre-norm encoder block (self-attention over tokens, then an FFN)."""

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        d = config.d_model
        self.n_heads = config.n_heads
        self.norm1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d)
        self.ff1 = nn.Linear(d, config.d_feedforward)
        self.ff2 = nn.Linear(config.d_feedforward, d)
        self.drop = nn.Dropout(config.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, d = x.shape
        H = self.n_heads
        qkv = self.qkv(self.norm1(x)).view(B, T, 3, H, d // H).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]  # (B, H, T, d_h)
        scores = q @ k.transpose(-1, -2) / math.sqrt(d // H)
        attended = (torch.softmax(scores, dim=-1) @ v).transpose(1, 2).reshape(B, T, d)
        x = x + self.drop(self.out(attended))
        return x + self.drop(self.ff2(torch.relu(self.ff1(self.norm2(x)))))


class RowHead(nn.Module):
    """Per-row queries from (stage, quantity, side) cross-attending to the tokens."""

    stage: torch.Tensor
    quantity: torch.Tensor
    side: torch.Tensor

    def __init__(self, spec: ProblemSpec, config: TransformerConfig) -> None:
        super().__init__()
        d = config.d_model
        quantity, names = spec.quantity_ids()
        stage = torch.as_tensor(spec.row_stage + 1)  # -1 (no stage) -> 0
        self.register_buffer("stage", stage, persistent=False)
        self.register_buffer("quantity", torch.as_tensor(quantity), persistent=False)
        self.register_buffer("side", torch.as_tensor(spec.row_side + 1), persistent=False)
        self.stage_embedding = nn.Embedding(int(stage.max()) + 1, d)
        self.quantity_embedding = nn.Embedding(len(names), d)
        self.side_embedding = nn.Embedding(3, d)
        self.n_heads = config.n_heads
        self.query = nn.Linear(d, d)
        self.key_value = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)
        self.norm = nn.LayerNorm(d)
        self.ff1 = nn.Linear(d, config.d_feedforward)
        self.ff2 = nn.Linear(config.d_feedforward, 1)

    def row_queries(self) -> torch.Tensor:
        """``(m, d)`` the learned description of each row."""
        return (
            self.stage_embedding(self.stage)
            + self.quantity_embedding(self.quantity)
            + self.side_embedding(self.side)
        )

    def forward(self, encoded: torch.Tensor) -> torch.Tensor:
        B, T, d = encoded.shape
        H = self.n_heads
        rows = self.row_queries()
        m = rows.shape[0]
        q = self.query(rows).view(m, H, d // H).transpose(0, 1)  # (H, m, d_h)
        kv = self.key_value(encoded).view(B, T, 2, H, d // H).permute(2, 0, 3, 1, 4)
        scores = q.unsqueeze(0) @ kv[0].transpose(-1, -2) / math.sqrt(d // H)  # (B,H,m,T)
        context = (torch.softmax(scores, dim=-1) @ kv[1]).transpose(1, 2).reshape(B, m, d)
        x = self.norm(rows + self.out(context))
        return self.ff2(torch.relu(self.ff1(x))).squeeze(-1)


class TokenTransformer(nn.Module):
    """Token encoder plus a head with ``n_outputs`` outputs (raw: logits or standardised z).

    Parameters
    ----------
    spec:
        The problem's tokens and rows.
    config:
        The architecture.
    n_outputs:
        ``m`` for Π^c (one logit per row), ``n`` for Π^w.
    skip:
        With ``config.unconstrained_skip``: the standardised feature map
        ``f̃(x)`` on *standardised* θ ``x``, ``(n_outputs, d)`` (zeros when
        omitted, e.g. before loading a state dict that holds it).
    """

    skip_matrix: torch.Tensor
    skip_offset: torch.Tensor

    def __init__(
        self,
        spec: ProblemSpec,
        config: TransformerConfig,
        n_outputs: int,
        skip: AffineMap | None = None,
    ) -> None:
        super().__init__()
        if config.head == "rows" and n_outputs != spec.n_rows:
            raise ConfigError("the 'rows' head predicts one output per constraint row (Π^c only)")
        self.config = config
        self.embedding = TokenEmbedding(spec, config.d_model)
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.n_layers))
        self.norm = nn.LayerNorm(config.d_model)
        self.head: nn.Module
        if config.head == "rows":
            self.head = RowHead(spec, config)
        else:
            self.head = nn.Linear(spec.n_tokens * config.d_model, n_outputs)
        if config.unconstrained_skip:
            if skip is None:
                skip = AffineMap(np.zeros((n_outputs, spec.n_params)), np.zeros(n_outputs))
            if skip.matrix.shape != (n_outputs, spec.n_params):
                raise ConfigError(
                    f"skip map has shape {skip.matrix.shape}, expected "
                    f"({n_outputs}, {spec.n_params})"
                )
            self.register_buffer("skip_matrix", torch.as_tensor(skip.matrix, dtype=torch.float32))
            self.register_buffer("skip_offset", torch.as_tensor(skip.offset, dtype=torch.float32))
            self.skip_gain = nn.Parameter(torch.zeros(n_outputs))
        if config.linear_skip:
            self.linear = nn.Linear(spec.n_params, n_outputs)
            nn.init.zeros_(self.linear.weight)
            nn.init.zeros_(self.linear.bias)
            if config.coupling:
                self.coupling = nn.Linear(n_outputs, n_outputs, bias=False)
                nn.init.zeros_(self.coupling.weight)
            last = cast(nn.Linear, self.head.ff2 if config.head == "rows" else self.head)
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)

    def encode(self, theta: torch.Tensor) -> torch.Tensor:
        """``(B, T, d)`` encodings of standardised θ ``(B, d_θ)``."""
        x = self.embedding(theta)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)

    def forward(self, theta: torch.Tensor) -> torch.Tensor:
        encoded = self.encode(theta)
        out = self.head(encoded if self.config.head == "rows" else encoded.flatten(1))
        if self.config.unconstrained_skip:
            out = out + self.skip_gain * (theta @ self.skip_matrix.T + self.skip_offset)
        if self.config.linear_skip:
            linear = self.linear(theta)
            out = out + linear
            if self.config.coupling:
                out = out + self.coupling(torch.relu(linear))
        return out
