"""Build of tmpc's C++ extensions: the qpOASES binding (``tmpc.solvers.qpoases_binding._qpoases``)
and the hot-path kernels of the execution loop (``tmpc.qp._kernels``, no dependency).

All metadata lives in ``pyproject.toml``; this file only declares the C++
extension, compiled against the libqpOASES and headers that ``cmeel-qpoases``
installs under ``<site-packages>/cmeel.prefix``. pip installs cmeel-qpoases
into its isolated build environment (``[build-system] requires``), so
``pip install -e ".[dev]"`` alone builds the binding on a fresh machine.

At run time the library is the one of the *installed* cmeel-qpoases (the build
environment is deleted after the build): ``tmpc/solvers/qpoases_.py`` loads it
before importing the extension, and the extension also carries the relative
run path ``$ORIGIN/../../../cmeel.prefix/lib`` that finds it in a regular
(non-editable) install.
"""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import setup

QPOASES_SONAME = "libqpOASES.so.3.2"


def _candidate_prefixes() -> list[Path]:
    prefixes = [Path(entry) / "cmeel.prefix" for entry in sys.path if entry]
    try:
        dist = metadata.distribution("cmeel-qpoases")
    except metadata.PackageNotFoundError:
        pass
    else:
        prefixes.insert(0, Path(str(dist.locate_file("cmeel.prefix"))))
    return prefixes


def find_cmeel_prefix() -> Path:
    """The ``cmeel.prefix`` folder holding qpOASES' headers and library."""
    for prefix in _candidate_prefixes():
        if (prefix / "include" / "qpOASES.hpp").is_file() and (
            prefix / "lib" / QPOASES_SONAME
        ).is_file():
            return prefix.resolve()
    raise RuntimeError(
        "tmpc's qpOASES binding needs cmeel-qpoases 3.2.2 in the build environment, and no "
        f"cmeel.prefix with include/qpOASES.hpp and lib/{QPOASES_SONAME} is on sys.path. "
        "Install with build isolation (plain `pip install -e .`), or, with "
        "--no-build-isolation, run `pip install cmeel-qpoases==3.2.2 pybind11` first."
    )


def qpoases_extension() -> Pybind11Extension:
    prefix = find_cmeel_prefix()
    return Pybind11Extension(
        "tmpc.solvers.qpoases_binding._qpoases",
        ["tmpc/solvers/qpoases_binding/qpoases_ext.cpp"],
        include_dirs=[str(prefix / "include")],
        library_dirs=[str(prefix / "lib")],
        libraries=["qpOASES"],
        runtime_library_dirs=["$ORIGIN/../../../cmeel.prefix/lib"],
        extra_compile_args=["-O3"],
        cxx_std=17,
    )


def kernels_extension() -> Pybind11Extension:
    return Pybind11Extension(
        "tmpc.qp._kernels",
        ["tmpc/qp/kernels_ext.cpp", "tmpc/qp/range_space_ext.cpp"],
        extra_compile_args=["-O3", "-fopenmp-simd"],
        cxx_std=17,
    )


def forward_extension() -> Pybind11Extension:
    # The deployed forward of the Π^c / Π^w transformers (tmpc/learn/deploy.py).
    return Pybind11Extension(
        "tmpc.learn._forward",
        ["tmpc/learn/forward_ext.cpp"],
        extra_compile_args=["-O3"],
        cxx_std=17,
    )


setup(
    ext_modules=[qpoases_extension(), kernels_extension(), forward_extension()],
    cmdclass={"build_ext": build_ext},
)
