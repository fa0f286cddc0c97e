"""Access to the compiled hot-path kernels (``tmpc.qp._kernels``), with a NumPy fallback.

The kernels are built by the set-up command (``pip install -e .``). When the
compiled module is missing — a source tree that was never installed — tmpc
falls back to the NumPy reference implementations, which give the same
numbers more slowly, and warns once.
"""

from __future__ import annotations

import importlib
import warnings
from types import ModuleType

__all__ = ["AVAILABLE", "compiled"]


def _load() -> ModuleType | None:
    try:
        module = importlib.import_module("tmpc.qp._kernels")
    except ImportError:
        warnings.warn(
            "tmpc's compiled kernels (tmpc.qp._kernels) are not built; using the slower NumPy "
            "versions. Run `pip install -e .` in the repository to build them.",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return module


_MODULE = _load()
#: True when the compiled kernels are importable.
AVAILABLE = _MODULE is not None


def compiled() -> ModuleType | None:
    """The compiled kernel module, or ``None`` when only NumPy is available."""
    return _MODULE
