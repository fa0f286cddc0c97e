"""``tmpc notebooks``: run the walk-through notebooks, and the set-up each of them starts with.

The notebooks in ``notebooks/`` are committed *executed*, so that a reader on
the web sees their tables and figures. Their outputs are computed on small data
(each notebook generates its own, or reads the committed ``results/``).

* :func:`setup` — the first code cell of every notebook: the repository's
  folders (:class:`NotebookPaths`), one BLAS thread, figures inline.
* :class:`NotebooksSettings` / :func:`run` — ``tmpc notebooks --execute``
  re-executes them and writes the outputs in place; ``--check`` only runs
  them, as CI does.
* :func:`execute_notebook` — one notebook, in memory (the tests call it); :func:`clean` and
  :func:`output_problems` keep outputs free of timings, terminal escapes and machine paths.
"""

from __future__ import annotations

import atexit
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tmpc.config import REPO_ROOT
from tmpc.errors import ConfigError, NotebookError

__all__ = [
    "INSTALL_HINT",
    "NotebookError",
    "NotebookPaths",
    "NotebooksSettings",
    "clean",
    "execute_notebook",
    "output_problems",
    "run",
    "setup",
]

#: What to run when nbclient, nbformat or ipykernel is missing.
INSTALL_HINT = "pip install -e '.[dev]' (or pip install nbclient nbformat ipykernel)"
#: Environment variables that move the folders :func:`setup` returns.
RESULTS_ENV, DATASETS_ENV = "TMPC_RESULTS", "TMPC_DATASETS"
#: Thread counts read by the numerical libraries loaded after :func:`setup` (PyTorch included).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Set for the kernels :func:`execute_notebook` starts: no progress bars, a fixed ``hash()``.
KERNEL_ENV = {"TQDM_DISABLE": "1", "PYTHONHASHSEED": "0"}

_ANSI = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b[@-Z\\-_]")


@dataclass(frozen=True)
class NotebookPaths:
    """The folders a notebook reads and writes.

    Attributes
    ----------
    repo:
        The repository root (:data:`tmpc.config.REPO_ROOT`).
    results:
        Result CSVs (``$TMPC_RESULTS``, default ``results/``).
    figures:
        The committed figures (``figures/``).
    datasets:
        Generated datasets (``$TMPC_DATASETS``, default ``datasets/``, not committed;
        their cards are, in ``results/datasets/``).
    work:
        A fresh scratch folder for the notebook's small data, removed when its kernel exits.
    """

    repo: Path
    results: Path
    figures: Path
    datasets: Path
    work: Path

    def show(self, path: Path | str) -> str:
        """``path`` as a notebook prints it: relative to the repository, or to ``<work>``."""
        path = Path(path)
        for root, label in ((self.work, "<work>"), (self.repo, "")):
            if path.is_relative_to(root):
                relative = path.relative_to(root).as_posix()
                return f"{label}/{relative}" if label else relative
        return str(path)


def setup(*, threads: int = 1) -> NotebookPaths:
    """The set-up every notebook starts with; returns the folders it needs.

    * ``threads`` BLAS / OpenMP threads, as the benchmarks time everything: the
      libraries loaded already are limited (threadpoolctl), those loaded later
      read :data:`THREAD_VARIABLES` (PyTorch's intra-op threads included);
    * no progress bars (``TQDM_DISABLE``) and no "IProgress not found" warning;
    * figures shown inline when running in a Jupyter kernel (even with ``MPLBACKEND=Agg``);
    * a scratch folder (:attr:`NotebookPaths.work`).
    """
    from threadpoolctl import threadpool_limits

    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    os.environ.setdefault("TQDM_DISABLE", "1")
    threadpool_limits(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)
    warnings.filterwarnings("ignore", message="IProgress not found")  # tqdm.auto in a kernel
    if "ipykernel" in sys.modules:  # in a Jupyter kernel: %matplotlib inline
        from IPython import get_ipython

        if (shell := get_ipython()) is not None:
            shell.run_line_magic("matplotlib", "inline")
    work = Path(tempfile.mkdtemp(prefix="tmpc_notebook_"))
    atexit.register(shutil.rmtree, work, ignore_errors=True)
    results = Path(os.environ.get(RESULTS_ENV, REPO_ROOT / "results"))
    datasets = Path(os.environ.get(DATASETS_ENV, REPO_ROOT / "datasets"))
    return NotebookPaths(REPO_ROOT, results, REPO_ROOT / "figures", datasets, work)


@dataclass(frozen=True)
class NotebooksSettings:
    """Settings of ``tmpc notebooks``.

    Attributes
    ----------
    execute:
        Run the notebooks and write their outputs into the files, in place.
    check:
        Only run them and check their outputs, writing nothing, as CI does (also what
        happens when ``--execute`` is not given).
    notebooks:
        Notebooks to run, by file name or its leading number (``01``, ``03_models``;
        default: every ``*.ipynb`` in ``folder``).
    folder:
        Folder of the notebooks.
    timeout:
        Seconds one cell may run before the notebook fails, > 0.
    kernel:
        Jupyter kernel that runs them.
    quiet:
        No line per notebook.
    """

    execute: bool = False
    check: bool = False
    notebooks: tuple[str, ...] = ()
    folder: Path = Path("notebooks")
    timeout: float = 300.0
    kernel: str = "python3"
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.execute and self.check:
            raise ConfigError(
                "give --execute (write the outputs) or --check (only run them), not both"
            )
        if not self.timeout > 0:
            raise ConfigError(f"--timeout must be > 0 seconds, got {self.timeout}")


def _jupyter() -> tuple[Any, Any]:
    """``(nbformat, nbclient)``, or a :class:`ConfigError` saying how to install them."""
    try:
        import nbclient
        import nbformat
    except ImportError as error:
        raise ConfigError(
            f"running notebooks needs nbclient and nbformat ({error}); {INSTALL_HINT}"
        ) from error
    return nbformat, nbclient


def _first_line(cell: Any) -> str:
    lines = [line for line in str(cell.source).splitlines() if line.strip()]
    return lines[0].strip()[:60] if lines else ""


def _where(path: Path, notebook: Any, index: int | None) -> str:
    if index is None:
        return path.name
    cells = notebook.cells
    return f"{path.name}, cell {index + 1} of {len(cells)} (`{_first_line(cells[index])}`)"


def execute_notebook(path: Path, *, timeout: float = 300.0, kernel: str = "python3") -> Any:
    """Execute the notebook ``path`` in memory, in its own folder; return it, cleaned.

    The file is not written. Raises :class:`NotebookError` naming the notebook
    and the cell when a cell fails, runs past ``timeout`` seconds, or kills its kernel.
    """
    nbformat, nbclient = _jupyter()
    from jupyter_client.kernelspec import NoSuchKernel
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    notebook = nbformat.read(path, as_version=4)
    running: dict[str, int] = {}
    client = nbclient.NotebookClient(
        notebook,
        timeout=timeout,
        kernel_name=kernel,
        record_timing=False,
        resources={"metadata": {"path": str(path.parent)}},
        extra_arguments=["--IPKernelApp.log_level=ERROR"],  # not the TCP warning per kernel
        on_cell_execute=lambda cell, cell_index: running.update(index=cell_index),
    )
    try:
        client.execute(env={**os.environ, **KERNEL_ENV})
    except CellExecutionError as error:
        where = _where(path, notebook, running.get("index"))
        trace = _strip_terminal(str(error)).strip().splitlines()[-12:]
        raise NotebookError(
            f"{where} raised {error.ename}: {_strip_terminal(error.evalue)}; fix the cell "
            "(open the notebook in Jupyter to debug it). The end of its traceback:\n"
            + "\n".join(trace)
        ) from error
    except (CellTimeoutError, DeadKernelError, NoSuchKernel) as error:
        where = _where(path, notebook, running.get("index"))
        raise NotebookError(
            f"{where} ran past --timeout {timeout:g} s; give a longer --timeout or less data"
            if isinstance(error, CellTimeoutError)
            else f"{where}: the kernel died ({error}): out of memory, or a crash in compiled code"
            if isinstance(error, DeadKernelError)
            else f"{path.name}: no Jupyter kernel {kernel!r}; {INSTALL_HINT}, or give --kernel"
        ) from error
    return clean(notebook)


def _strip_terminal(text: str) -> str:
    """``text`` without ANSI escapes, each line as a terminal leaves it after ``\\r``."""
    text = _ANSI.sub("", text)
    if "\r" not in text:
        return text
    lines = (line.rstrip("\r").rpartition("\r")[2] for line in text.split("\n"))
    return "\n".join(lines)


def clean(notebook: Any) -> Any:
    """Drop what churns or leaks from an executed notebook (in place, and returned).

    Execution timings (``metadata.execution``) go; consecutive prints to one
    stream become one output; stream text, tracebacks and plain-text results
    lose ANSI escapes and progress-bar redraws (``\\r``).
    """
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        cell.metadata.pop("execution", None)
        cell.outputs = _merge_streams(cell.outputs)
        for output in cell.outputs:
            if output.output_type == "stream":
                output.text = _strip_terminal(output.text)
            elif output.output_type == "error":
                output.traceback = [_strip_terminal(line) for line in output.traceback]
            elif "text/plain" in output.get("data", {}):
                output.data["text/plain"] = _strip_terminal(output.data["text/plain"])
    return notebook


def _merge_streams(outputs: list[Any]) -> list[Any]:
    """Consecutive outputs to one stream as one (where a kernel splits them depends on timing)."""
    merged: list[Any] = []
    for output in outputs:
        last = merged[-1] if merged else {}
        if output.output_type == "stream" and last.get("name") == output.get("name"):
            last["text"] += output.text
        else:
            merged.append(output)
    return merged


def _machine_paths() -> re.Pattern[str]:
    """Absolute folders of this machine that must not appear in an output."""
    roots = {str(REPO_ROOT), tempfile.gettempdir(), str(Path.home()), sys.prefix, "/work", "/tmp"}
    roots |= {os.path.realpath(root) for root in roots}
    roots = {root.rstrip("/") for root in roots if len(root.rstrip("/")) > 1}
    alternatives = "|".join(re.escape(root) for root in sorted(roots, key=len, reverse=True))
    return re.compile(rf"(?<![\w.~-])(?:{alternatives})(?=/|\b)")


def _output_texts(output: Any) -> list[str]:
    """The text of an output (images and other binary data left out)."""
    if output.output_type == "stream":
        return [output.text]
    if output.output_type == "error":
        return [output.ename, output.evalue, *output.traceback]
    data = output.get("data", {})
    return [str(v) for k, v in data.items() if k.startswith("text/") or k.endswith("json")]


def output_problems(notebook: Any) -> list[str]:
    """What keeps an executed notebook's outputs from being committed, one line per cell."""
    paths = _machine_paths()
    problems = []
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "code":
            continue
        found = []
        for output in cell.outputs:
            if output.output_type == "error":
                found.append(f"an error ({output.ename})")
            for text in _output_texts(output):
                if _ANSI.search(text) or "\r" in text:
                    found.append("terminal escapes or a progress bar")
                match = paths.search(text)
                if match:
                    found.append(f"the machine path {text[match.start() :].split()[0]!r}")
        if found:
            what = ", ".join(dict.fromkeys(found))
            problems.append(f"cell {index + 1} (`{_first_line(cell)}`): {what}")
    return problems


def _select(folder: Path, names: tuple[str, ...]) -> list[Path]:
    """The notebooks of ``folder`` that ``names`` pick (all when none)."""
    found = sorted(folder.glob("*.ipynb")) if folder.is_dir() else []
    if not found:
        raise ConfigError(
            f"no notebooks (*.ipynb) in {folder.resolve()}: run from the repository root "
            "or give --folder"
        )
    if not names:
        return found
    chosen = [p for p in found if any(p.name == n or p.stem.startswith(n) for n in names)]
    unknown = [n for n in names if not any(p.name == n or p.stem.startswith(n) for p in found)]
    if unknown:
        known = ", ".join(p.stem for p in found)
        raise ConfigError(f"no notebook {', '.join(unknown)} in {folder}; there are {known}")
    return chosen


def _write(notebook: Any, path: Path) -> bool:
    """Write ``notebook`` to ``path`` if that changes the file; whether it did."""
    nbformat, _ = _jupyter()
    nbformat.validate(notebook)
    text = nbformat.writes(notebook)
    text += "" if text.endswith("\n") else "\n"
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return False
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return True


def _run_one(path: Path, settings: NotebooksSettings) -> str:
    """Execute one notebook, check its outputs, write it when asked; what happened."""
    notebook = execute_notebook(path, timeout=settings.timeout, kernel=settings.kernel)
    problems = output_problems(notebook)
    if problems:
        raise NotebookError(
            f"{path.name}: outputs not fit to commit (print paths relative to the "
            "repository, with NotebookPaths.show; disable progress bars):\n  "
            + "\n  ".join(problems)
        )
    shown = sum(1 for cell in notebook.cells if cell.cell_type == "code" and cell.outputs)
    if not settings.execute:
        return f"ran, {shown} cells with output"
    return f"{shown} cells with output, " + ("written" if _write(notebook, path) else "unchanged")


def run(settings: NotebooksSettings) -> int:
    """Entry point of ``tmpc notebooks``: each notebook in turn, a line each; the failures
    (a failing notebook does not stop the others) raised together at the end."""
    paths = _select(settings.folder, settings.notebooks)
    failures: list[str] = []
    start = time.perf_counter()
    for number, path in enumerate(paths, 1):
        began = time.perf_counter()
        try:
            outcome = _run_one(path, settings)
        except NotebookError as error:
            failures.append(str(error))
            outcome = "FAILED"
        seconds = time.perf_counter() - began
        if not settings.quiet:
            print(
                f"[{number}/{len(paths)}] {path.name:28s} {seconds:6.1f} s  {outcome}", flush=True
            )
    if failures:
        raise NotebookError(
            f"{len(failures)} of {len(paths)} notebooks failed:\n" + "\n\n".join(failures)
        )
    if not settings.quiet:
        verb = "executed and wrote" if settings.execute else "ran (nothing written)"
        print(f"{verb} {len(paths)} notebooks in {time.perf_counter() - start:.1f} s")
    return 0
