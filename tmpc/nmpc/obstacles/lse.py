r"""Log-sum-exp merging of obstacle constraints (the paper's Section III-E).

The formula
-----------
The kept constraints :math:`g_j \le 0`, j = 1..m, of one stage become

.. math::

    \mathrm{LSE}_β(g) := \frac1β \log \sum_{j=1}^{m} e^{β g_j} \;\le\; 0 ,\qquad β > 0 .

The paper writes :math:`\log \sum_j e^{β g_j} \le 0` without the :math:`1/β`.
Both define the *same* feasible set (dividing by β > 0 keeps the sign); tmpc
keeps the :math:`1/β` because it makes the merged function a smooth
approximation of :math:`\max_j g_j` *in the units of g* (m²):

* bounds: :math:`\max_j g_j \le \mathrm{LSE}_β(g) \le \max_j g_j + \log(m)/β`;
* scale invariance: :math:`\mathrm{LSE}_{β/s}(s g) = s\,\mathrm{LSE}_β(g)` for
  s > 0, so rescaling the constraints rescales the merged one alike, and its
  gradient :math:`\sum_j w_j \nabla g_j` (softmax weights
  :math:`w_j = e^{β g_j} / \sum_i e^{β g_i}`) is a convex combination of the
  original gradients, whatever β. Without :math:`1/β` the merged value and its
  gradient grow with β, so IPOPT's feasibility tolerance and multipliers would
  mean different things for every β.

Inclusion direction
-------------------
Because :math:`\mathrm{LSE}_β \ge \max`, the merged feasible set is *contained
in* the original one:

.. math::

    \mathcal S^c = \{\mathrm{LSE}_β(g) \le 0\} \subseteq
    \mathcal S = \{g_j \le 0\ \forall j\}
    \supseteq \{\max_j g_j \le -\log(m)/β\},

so every point the merged problem accepts is feasible for the kept
constraints, and :math:`\mathcal S^c \to \mathcal S` as β → ∞. The paper states
the opposite inclusion (:math:`\mathcal S \subseteq \mathcal S^c`); that holds
for a smooth *min* (an outer approximation of the obstacles' union is an inner
approximation of free space), not for log-sum-exp of the constraint values.
The price of the inner approximation is conservatism: the merged optimum keeps
a clearance of up to :math:`\log(m)/β` m² and its cost is at least the
original optimum's (gap measured by ``tmpc bench nmpc``).

Per-stage merge
---------------
tmpc merges per stage: stage k keeps one constraint
:math:`\mathrm{LSE}_β(g_{k,1..m}) \le 0` over the kept obstacles. A global merge
over all (k, j) is also contained in the original set, but its bound is
:math:`\log(Nm)/β` instead of :math:`\log(m)/β`, its single row couples every
stage (a dense 2N × 2N Hessian block instead of N 2 × 2 blocks) and one
multiplier has to price the whole trajectory. Input limits stay simple bounds
(IPOPT handles bounds natively; the paper also merges input constraints).

Batched evaluation
------------------
:class:`LSEEvaluator` computes, for all N stages and m obstacles at once (PyTorch,
on the CPU or a CUDA device), with :math:`D_{kj} = p_k - c_j`:

.. math::

    \nabla_{p_k} \mathrm{LSE} = -2 \sum_j w_{kj} D_{kj},\qquad
    \nabla^2_{p_k} \mathrm{LSE} = -2 I + 4β \Bigl(\sum_j w_{kj} D_{kj} D_{kj}^\top
        - \bar D_k \bar D_k^\top\Bigr),\quad \bar D_k = \sum_j w_{kj} D_{kj}.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tmpc.errors import InvalidParameterError

__all__ = ["LSEEvaluator", "lse", "lse_casadi", "lse_gap_bound", "resolve_device"]

FloatArray = NDArray[np.float64]

#: Added (negated) to masked-out entries of the symbolic merge: e^{-β·MASKED} = 0.
MASKED_OFFSET = 1e3
#: Terms below e^{-CUTOFF} times the largest are dropped from the sum (each weighs < 2e-22,
#: below float64 resolution next to the largest term's 1; computing exp of underflowing
#: arguments is an order of magnitude slower on CPUs).
CUTOFF = 50.0


def lse(g: ArrayLike, beta: float, axis: int = -1) -> FloatArray:
    """(1/β) log Σ_j exp(β g_j) along ``axis`` (NumPy reference, overflow-safe)."""
    g = np.asarray(g, dtype=float)
    _check_beta(beta)
    if g.shape[axis] == 0:
        raise InvalidParameterError("the log-sum-exp of no constraint is -inf; merge >= 1 value")
    top = np.max(g, axis=axis, keepdims=True)
    total = np.sum(np.exp(beta * (g - top)), axis=axis, keepdims=True)
    return np.asarray(np.squeeze(top + np.log(total) / beta, axis=axis))


def lse_gap_bound(m: int, beta: float) -> float:
    """log(m)/β: the most by which LSE_β exceeds the max of m values."""
    _check_beta(beta)
    return math.log(max(m, 1)) / beta


def lse_casadi(values: Any, beta: float) -> Any:
    """The merged constraint of a CasADi column vector (SX or MX), overflow-safe.

    Shifted by the largest entry; terms below e^{-CUTOFF} of it are clamped there
    (as in :class:`LSEEvaluator`, an error below float64 resolution).
    """
    import casadi

    _check_beta(beta)
    scaled = beta * values
    top = casadi.mmax(scaled)
    terms = casadi.exp(casadi.fmax(scaled - top, -CUTOFF))
    return (top + casadi.log(casadi.sum1(terms))) / beta


def resolve_device(device: str) -> str:
    """``"cpu"``, ``"cuda"`` (needs a CUDA device) or ``"auto"`` (CUDA when present)."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InvalidParameterError(
            f"device {device!r} asked for but torch.cuda.is_available() is false; "
            "use device='cpu' or 'auto'"
        )
    if not (device == "cpu" or device.startswith("cuda")):
        raise InvalidParameterError(f"device must be 'cpu', 'cuda[:i]' or 'auto', got {device!r}")
    return device


def _check_beta(beta: float) -> None:
    if not (np.isfinite(beta) and beta > 0):
        raise InvalidParameterError(f"β must be a finite number > 0, got {beta}")


class LSEEvaluator:
    """Value, gradient and Hessian of the per-stage merged constraint, batched in PyTorch.

    ``set_obstacles(centres, inflated_radii)`` sets the m kept obstacles;
    ``value(P)``, ``gradient(P)`` and ``hessian(P, weights)`` take the ``(N, 2)``
    positions p_1..p_N and return NumPy arrays. The intermediate tensors of the
    last P are cached, so IPOPT's value, Jacobian and Hessian calls at one
    iterate cost one evaluation plus the derivative terms.

    Parameters
    ----------
    beta:
        β [1/m²].
    device:
        ``"cpu"``, ``"cuda"`` or ``"auto"`` (see :func:`resolve_device`).
    """

    def __init__(self, beta: float, device: str = "cpu") -> None:
        import torch

        _check_beta(beta)
        self.beta = float(beta)
        self.device = resolve_device(device)
        self._torch = torch
        self._centres = torch.zeros((0, 2), dtype=torch.float64, device=self.device)
        self._radii2 = torch.zeros(0, dtype=torch.float64, device=self.device)
        self._key: bytes | None = None
        self._cache: dict[str, Any] = {}
        #: Number of distinct positions evaluated since the last ``set_obstacles``.
        self.evaluations = 0

    @property
    def n_obstacles(self) -> int:
        """m, the number of merged obstacles."""
        return int(self._radii2.shape[0])

    def set_obstacles(self, centres: ArrayLike, inflated_radii: ArrayLike) -> None:
        """Merge these ``(m, 2)`` centres [m] with radii r_j + δ [m] from now on (m >= 1)."""
        torch = self._torch
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        radii = np.asarray(inflated_radii, dtype=float).reshape(-1)
        if centres.shape[0] != radii.size or radii.size == 0:
            raise InvalidParameterError(
                f"set_obstacles needs m >= 1 centres and as many radii, got {centres.shape[0]} "
                f"and {radii.size}; solve without the merged constraint when nothing is kept"
            )
        if not (np.all(np.isfinite(centres)) and np.all(np.isfinite(radii))):
            raise InvalidParameterError("obstacle centres and radii must be finite")
        self._centres = torch.as_tensor(centres, dtype=torch.float64, device=self.device)
        self._radii2 = torch.as_tensor(radii**2, dtype=torch.float64, device=self.device)
        self._key = None
        self._cache = {}
        self.evaluations = 0

    def _prepare(self, positions: ArrayLike) -> dict[str, Any]:
        p = np.ascontiguousarray(positions, dtype=float).reshape(-1, 2)
        key = p.tobytes()
        if key == self._key:
            return self._cache
        torch = self._torch
        pt = torch.as_tensor(p, device=self.device)
        dx = pt[:, 0:1] - self._centres[None, :, 0]
        dy = pt[:, 1:2] - self._centres[None, :, 1]
        scaled = self.beta * (self._radii2[None, :] - dx * dx - dy * dy)
        top = torch.amax(scaled, dim=1, keepdim=True)
        shifted = scaled - top
        # exp of an underflowing argument is an order of magnitude slower: drop terms below
        # e^-CUTOFF of the largest (their weight is < 2e-22 each, below float64 resolution)
        terms = torch.exp(shifted.clamp(min=-CUTOFF)) * (shifted > -CUTOFF)
        self._key = key
        self._cache = {"dx": dx, "dy": dy, "top": top[:, 0], "terms": terms}
        self.evaluations += 1
        return self._cache

    def value(self, positions: ArrayLike) -> FloatArray:
        """``(N,)`` LSE_β(g_{k,·}) [m²]."""
        cache = self._prepare(positions)
        if "value" not in cache:
            total = cache["total"] = cache["terms"].sum(dim=1)
            cache["value"] = ((cache["top"] + self._torch.log(total)) / self.beta).cpu().numpy()
        return np.asarray(cache["value"])

    def weights(self, positions: ArrayLike) -> FloatArray:
        """``(N, m)`` softmax weights w_{kj}: the share of each obstacle in the merged row."""
        return np.asarray(self._weights(self._prepare(positions)).cpu().numpy())

    def _weights(self, cache: dict[str, Any]) -> Any:
        if "weights" not in cache:
            total = cache.get("total")
            if total is None:
                total = cache["total"] = cache["terms"].sum(dim=1)
            w = cache["weights"] = cache["terms"] / total[:, None]
            cache["mean_x"] = (w * cache["dx"]).sum(dim=1)
            cache["mean_y"] = (w * cache["dy"]).sum(dim=1)
        return cache["weights"]

    def gradient(self, positions: ArrayLike) -> FloatArray:
        """``(N, 2)`` ∇_{p_k} LSE_β(g_{k,·}) [m]."""
        cache = self._prepare(positions)
        if "gradient" not in cache:
            self._weights(cache)
            mean = self._torch.stack([cache["mean_x"], cache["mean_y"]], dim=1)
            cache["gradient"] = (-2.0 * mean).cpu().numpy()
        return np.asarray(cache["gradient"])

    def hessian(self, positions: ArrayLike, weights: ArrayLike | None = None) -> FloatArray:
        """``(N, 2, 2)`` ∇²_{p_k} LSE_β(g_{k,·}), times ``weights[k]`` when given (λ_k)."""
        torch = self._torch
        cache = self._prepare(positions)
        if "hessian" not in cache:
            w = self._weights(cache)
            dx, dy, mx, my = cache["dx"], cache["dy"], cache["mean_x"], cache["mean_y"]
            sxx = (w * dx * dx).sum(dim=1) - mx * mx
            sxy = (w * dx * dy).sum(dim=1) - mx * my
            syy = (w * dy * dy).sum(dim=1) - my * my
            second = torch.stack([sxx, sxy, sxy, syy], dim=1).reshape(-1, 2, 2)
            eye = torch.eye(2, dtype=torch.float64, device=self.device)
            cache["hessian"] = -2.0 * eye + 4.0 * self.beta * second
        hess = cache["hessian"]
        if weights is not None:
            lam = torch.as_tensor(np.asarray(weights, dtype=float), device=self.device)
            hess = lam[:, None, None] * hess
        return np.asarray(hess.cpu().numpy())
