"""The timing discipline shared by the benchmarks (:mod:`tmpc.experiments.clock`)."""

from __future__ import annotations

import pytest

from tmpc.experiments import clock as clock_module
from tmpc.experiments.clock import median_time, single_thread


class FakeClock:
    """``time.perf_counter`` (seconds; :meth:`ns`: ``perf_counter_ns``) under test control:
    each call's duration is scripted."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def ns(self) -> int:
        return round(self.now * 1e9)


def test_median_time_returns_the_result_of_the_median_call(monkeypatch) -> None:
    clock = FakeClock()
    monkeypatch.setattr(clock_module.time, "perf_counter", clock)
    durations = iter([0.0, 0.02, 0.005])

    def call() -> float:
        duration = next(durations)
        clock.now += duration  # the call "takes" its scripted duration
        return duration

    seconds, result = median_time(call, 3)
    assert result == 0.005  # the middle one of (0, 0.005, 0.02), not the last call
    assert seconds == pytest.approx(0.005)


def test_median_time_runs_before_untimed_before_every_call(monkeypatch) -> None:
    clock = FakeClock()
    monkeypatch.setattr(clock_module.time, "perf_counter", clock)
    events: list[str] = []

    def before() -> None:
        events.append("before")
        clock.now += 1.0  # a slow set-up that must not be counted

    def call() -> None:
        events.append("call")
        clock.now += 0.25

    seconds, _ = median_time(call, 4, before=before)
    assert events == ["before", "call"] * 4
    assert seconds == pytest.approx(0.25)  # `before` is not timed


def test_single_thread_limits_torch_and_restores_it() -> None:
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    with single_thread():
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == threads
