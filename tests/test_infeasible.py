"""An infeasible QP is reported as infeasible within seconds, by every solver and by the loop.

Each case runs in its own subprocess under a timeout that this harness
enforces, so a backend that hangs fails its test instead of stalling the
suite; the bound is generous (a slow machine is not a hang).
"""

from __future__ import annotations

import pytest
from bounded_case import run_bounded

from tmpc.solvers import SOLVERS

CASE = """
import json, sys, time
import numpy as np
import tmpc
from tmpc.control.loop import TransformerMPC
from tmpc.learn.predictor import AllInactivePredictor

solver = sys.argv[1]
robot = tmpc.load_robot("crazyflie")
theta = np.zeros(robot.qp.n_params)
theta[0] = 50.0  # 50 m outside the position box: no input sequence gets back in time
qp = robot.qp.instantiate(theta)
report = {}
for name, call in (
    ("solve", lambda: tmpc.solve(qp, solver)),
    ("loop", lambda: TransformerMPC(
        robot.qp, AllInactivePredictor(robot.qp.n_params, robot.qp.m), solver).solve(theta)),
):
    start = time.perf_counter()
    try:
        call()
        outcome = "answered"
    except tmpc.TmpcError as error:
        outcome = type(error).__name__
    report[name] = [outcome, time.perf_counter() - start]
print(json.dumps(report))
"""


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_qp_is_reported_in_bounded_time(solver: str) -> None:
    report = run_bounded(CASE, solver)
    assert report["solve"][0] == "InfeasibleProblemError", report
    assert report["loop"][0] == "InfeasibleProblemError", report
