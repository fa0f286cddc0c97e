"""tmpc: TransformerMPC reproduced — learned active sets for certified, faster MPC.

The central objects:

* :class:`tmpc.qp.program.QP`, :class:`tmpc.qp.parametric.ParametricQP`,
  :func:`tmpc.qp.certificate.certify`
* :func:`tmpc.solvers.solve` over :data:`tmpc.solvers.SOLVERS`
* :class:`tmpc.mpc.linear_mpc.LinearMPC` (condensed and sparse QPs of a linear MPC)
* :func:`tmpc.robots.load` (Upkie, Crazyflie, Atlas)
* :class:`tmpc.TransformerMPC` (predict → reduce → solve → verify → repair)
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = ["TransformerMPC", "__version__"]


def __getattr__(name: str) -> Any:
    # The pipeline pulls in PyTorch; import it only when asked for.
    if name == "TransformerMPC":
        from tmpc.control.loop import TransformerMPC

        return TransformerMPC
    raise AttributeError(f"module 'tmpc' has no attribute {name!r}")
