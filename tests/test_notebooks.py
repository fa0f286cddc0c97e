"""Every notebook in ``notebooks/`` is committed executed, with clean outputs, and still runs.

The notebooks generate their own small data or read the committed results (``results/``;
``TMPC_RESULTS`` and ``TMPC_DATASETS`` move the folders, see
:func:`tmpc.outputs.notebooks.setup`), so they also run on a clean clone.
``tmpc notebooks --execute`` rewrites their outputs; the execution test here is what
``tmpc notebooks --check`` does: it runs each notebook in memory, never writing the file.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
import shutil
from pathlib import Path
from typing import Any

import pytest

from tmpc.cli.main import main
from tmpc.config import REPO_ROOT
from tmpc.errors import ConfigError
from tmpc.outputs.notebooks import (
    NotebookPaths,
    NotebooksSettings,
    clean,
    execute_notebook,
    output_problems,
)

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")

NOTEBOOKS = sorted((REPO_ROOT / "notebooks").glob("*.ipynb"))
#: Seconds one cell may run (the notebooks take 2–20 s each on the 2-core development machine).
TIMEOUT = 300
#: Notebooks that take more than 10 s (they train models).
SLOW = {"03_models"}
#: What no committed output may contain: this machine's folders, terminal escapes.
FORBIDDEN = re.compile(rf"(?<![\w.])/(?:work|tmp)/|{re.escape(str(REPO_ROOT))}|\x1b\[|\r")


def _ids(path: Path) -> str:
    return path.stem


def _code_cells(notebook: Any) -> list[Any]:
    return [cell for cell in notebook.cells if cell.cell_type == "code"]


def _texts(output: Any) -> list[str]:
    """The text of an output (images left out)."""
    if output.output_type == "stream":
        return [output.text]
    if output.output_type == "error":
        return [output.evalue, *output.traceback]
    return [str(v) for k, v in output.get("data", {}).items() if not k.startswith("image/")]


def _kinds(cell: Any) -> set[str]:
    """What a cell shows: stream names and MIME types."""
    return {
        output.get("name", output.output_type) if output.output_type == "stream" else mime
        for output in cell.outputs
        for mime in (output.get("data") or {"": None})
    }


def test_there_is_a_notebook_per_section() -> None:
    prefixes = {path.name[:2] for path in NOTEBOOKS}
    assert {"01", "02", "03", "04", "05", "06", "07"} <= prefixes


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_committed_executed_with_clean_outputs(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    assert notebook.cells[0].cell_type == "markdown", "a notebook starts with its prose"
    cells = _code_cells(notebook)
    first = [line for line in cells[0].source.splitlines() if line.strip()]
    assert len(first) <= 2 and "setup()" in cells[0].source, "the first code cell calls setup()"
    assert [cell.execution_count for cell in cells] == list(range(1, len(cells) + 1)), (
        f"{path.name}: commit it executed in order: tmpc notebooks --execute"
    )
    assert sum(bool(cell.outputs) for cell in cells) >= len(cells) // 2
    for index, cell in enumerate(cells):
        assert "execution" not in cell.metadata, f"{path.name}: execution timings committed"
        for output in cell.outputs:
            assert output.output_type != "error", f"{path.name}: code cell {index} failed"
            for text in _texts(output):
                match = FORBIDDEN.search(text)
                assert match is None, (
                    f"{path.name}, code cell {index}: {text[match.start() :][:80]!r} "
                    "(a machine path, a terminal escape or a progress bar)"
                )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_imports_resolve(path: Path) -> None:
    """Every ``from tmpc... import name`` in a notebook exists, also in branches not run."""
    notebook = nbformat.read(path, as_version=4)
    for cell in _code_cells(notebook):
        for node in ast.walk(ast.parse(cell.source)):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tmpc"):
                module = importlib.import_module(node.module or "")
                for alias in node.names:
                    assert hasattr(module, alias.name) or importlib.util.find_spec(
                        f"{node.module}.{alias.name}"
                    ), f"{path.name}: {node.module} has no {alias.name}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("tmpc"):
                        importlib.import_module(alias.name)


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW else p for p in NOTEBOOKS],
    ids=_ids,
)
def test_notebook_executes(path: Path) -> None:
    committed_bytes = path.read_bytes()
    fresh = execute_notebook(path, timeout=TIMEOUT)  # in memory; raises on a failing cell
    assert path.read_bytes() == committed_bytes, "the test must not rewrite the notebook"
    assert output_problems(fresh) == []
    committed = {cell.id: cell for cell in _code_cells(nbformat.reads(committed_bytes, 4))}
    for cell in _code_cells(fresh):
        if cell.outputs:
            assert committed[cell.id].outputs, (
                f"{path.name}: the cell starting {cell.source.splitlines()[0]!r} shows output "
                "but none is committed: run tmpc notebooks --execute"
            )
            assert _kinds(cell) <= _kinds(committed[cell.id]), f"{path.name}: outputs differ"


def _notebook(folder: Path, name: str, *sources: str) -> Path:
    notebook = nbformat.v4.new_notebook()
    notebook.cells = [nbformat.v4.new_markdown_cell("# a test notebook")]
    notebook.cells += [nbformat.v4.new_code_cell(source) for source in sources]
    path = folder / name
    nbformat.write(notebook, path)
    return path


def test_check_writes_nothing_and_execute_writes_outputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "01_mpc_as_qp.ipynb"
    shutil.copy(REPO_ROOT / "notebooks" / path.name, path)
    notebook = nbformat.read(path, as_version=4)
    for cell in _code_cells(notebook):
        cell.outputs, cell.execution_count = [], None
    nbformat.write(notebook, path)
    stripped = path.read_bytes()

    assert main(["notebooks", "--check", "--folder", str(tmp_path), "--notebooks", "01"]) == 0
    assert path.read_bytes() == stripped
    assert "[1/1] 01_mpc_as_qp.ipynb" in capsys.readouterr().out

    assert main(["notebooks", "--execute", "--folder", str(tmp_path)]) == 0
    assert "written" in capsys.readouterr().out
    executed = nbformat.read(path, as_version=4)
    assert all(cell.execution_count for cell in _code_cells(executed))
    assert any(cell.outputs for cell in _code_cells(executed))
    assert output_problems(executed) == []


def test_a_failing_cell_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _notebook(tmp_path, "broken.ipynb", "x = 1", "print(x)", "1 / 0", "print('never')")
    before = path.read_bytes()
    assert main(["notebooks", "--execute", "--folder", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "tmpc: error:" in error and "broken.ipynb, cell 4 of 5 (`1 / 0`)" in error
    assert "ZeroDivisionError" in error
    assert path.read_bytes() == before, "a failing notebook is not written"


def test_a_slow_cell_times_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _notebook(tmp_path, "slow.ipynb", "import time\ntime.sleep(60)")
    assert main(["notebooks", "--check", "--timeout", "2", "--folder", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "slow.ipynb, cell 2 of 2 (`import time`) ran past --timeout 2 s" in error


def test_clean_drops_timings_escapes_and_progress_bars() -> None:
    cell = nbformat.v4.new_code_cell("print()")
    cell.metadata["execution"] = {"iopub.status.busy": "2026-01-01T00:00:00Z"}
    cell.outputs = [
        nbformat.v4.new_output("stream", name="stdout", text="\x1b[31mred\x1b[0m\n"),
        nbformat.v4.new_output("stream", name="stdout", text="10%\r50%\r100%\n"),
        nbformat.v4.new_output("stream", name="stderr", text="in /tmp/tmpc_x/file\n"),
    ]
    notebook = nbformat.v4.new_notebook(cells=[cell])
    problems = output_problems(notebook)
    assert len(problems) == 1 and "terminal escapes" in problems[0] and "/tmp/tmpc_x" in problems[0]
    clean(notebook)
    assert "execution" not in cell.metadata
    assert [(o.name, o.text) for o in cell.outputs] == [
        ("stdout", "red\n100%\n"),
        ("stderr", "in /tmp/tmpc_x/file\n"),
    ]
    assert "machine path" in output_problems(notebook)[0]


def test_paths_print_relative(tmp_path: Path) -> None:
    root = REPO_ROOT
    paths = NotebookPaths(root, root / "results", root / "figures", root, tmp_path)
    assert paths.show(root / "results" / "sweep.csv") == "results/sweep.csv"
    assert paths.show(tmp_path / "upkie") == "<work>/upkie"


def test_settings_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not both"):
        NotebooksSettings(execute=True, check=True)
    with pytest.raises(ConfigError, match="timeout"):
        NotebooksSettings(timeout=0)
    assert main(["notebooks", "--notebooks", "99", "--folder", str(REPO_ROOT / "notebooks")]) == 2
    assert main(["notebooks", "--folder", str(tmp_path)]) == 2
