"""The timing discipline shared by the benchmarks (:mod:`tmpc.experiments.clock`)."""

from __future__ import annotations

import time

import pytest

from tmpc.experiments.clock import median_time, single_thread


def test_median_time_returns_the_result_of_the_median_call() -> None:
    delays = iter([0.0, 0.02, 0.005])
    calls: list[float] = []

    def call() -> float:
        delay = next(delays)
        calls.append(delay)
        time.sleep(delay)
        return delay

    seconds, result = median_time(call, 3)
    assert result == 0.005  # the middle one of (0, 0.005, 0.02), not the last call
    assert 0.004 <= seconds < 0.02
    assert len(calls) == 3


def test_median_time_runs_before_untimed_before_every_call() -> None:
    events: list[str] = []

    def before() -> None:
        events.append("before")
        time.sleep(0.02)

    seconds, _ = median_time(lambda: events.append("call"), 4, before=before)
    assert events == ["before", "call"] * 4
    assert seconds < 0.02  # the sleep in `before` is not timed


def test_single_thread_limits_torch_and_restores_it() -> None:
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    with single_thread():
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == threads
