"""Obstacle constraints of the NMPC: the log-sum-exp merge and its CasADi bridge.

* :mod:`tmpc.nmpc.obstacles.lse` — the merged constraint, its bounds, a batched
  PyTorch evaluator (CPU or CUDA) of value, gradient and Hessian, and the
  CasADi-symbolic form.
* :mod:`tmpc.nmpc.obstacles.callback` — CasADi callbacks that let IPOPT call the
  batched evaluator.
"""
