"""Nonlinear MPC among many obstacles: learned constraint removal and log-sum-exp merging.

The paper's Section III-E, built and measured (``tmpc bench nmpc``):

* :mod:`~tmpc.nmpc.problem` — the unicycle NMPC among K circular obstacles
  (:class:`NMPCConfig`, :class:`Scene` θ, :class:`NMPCProblem`);
* :mod:`~tmpc.nmpc.sampling` — random scenes at constant obstacle density;
* :mod:`~tmpc.nmpc.nlp` and :mod:`~tmpc.nmpc.solve` — CasADi NLPs (full,
  reduced to kept obstacles, merged) solved by IPOPT (:class:`NMPCSolver`);
* :mod:`~tmpc.nmpc.obstacles.lse` — the per-stage log-sum-exp merge, its bounds
  and inclusion, and the batched PyTorch evaluator (CPU or CUDA) that IPOPT calls
  through :mod:`~tmpc.nmpc.obstacles.callback`;
* :mod:`~tmpc.nmpc.verify` — the full problem's feasibility and KKT check, and
  what it does (not) certify for a non-convex NMPC;
* :mod:`~tmpc.nmpc.dataset` and :mod:`~tmpc.nmpc.model` — solved scenes and the
  transformer over obstacle tokens that predicts the active obstacles;
* :mod:`~tmpc.nmpc.pipeline` — predict → reduce → solve → verify → repair or
  fall back (:class:`RemovalNMPC`);
* :mod:`~tmpc.nmpc.experiment` — the benchmark's methods and rows.

Importing this package imports neither CasADi nor PyTorch; the modules do.
"""

from __future__ import annotations

from typing import Any

__all__ = ["NMPCConfig", "NMPCProblem", "NMPCSolver", "RemovalNMPC", "Scene"]

_EXPORTS = {
    "NMPCConfig": "tmpc.nmpc.problem",
    "NMPCProblem": "tmpc.nmpc.problem",
    "Scene": "tmpc.nmpc.problem",
    "NMPCSolver": "tmpc.nmpc.solve",
    "RemovalNMPC": "tmpc.nmpc.pipeline",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'tmpc.nmpc' has no attribute {name!r}")
