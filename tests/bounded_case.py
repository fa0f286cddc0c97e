"""Run a test case in a subprocess under a timeout the harness enforces (a hang fails the test)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest

#: Seconds a whole case (interpreter start, imports, the solves) may take: generous, since a
#: slow machine is not a hang.
HARNESS_TIMEOUT = 120.0


def run_bounded(code: str, solver: str, timeout: float = HARNESS_TIMEOUT) -> dict[str, Any]:
    """The JSON report ``code`` prints last, run as ``python -c code solver``; fails on a hang."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", code, solver],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{solver} did not return within {timeout:.0f} s on an infeasible QP")
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])
