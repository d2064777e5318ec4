"""The rate scheduler and the latency queue."""

import time

import pytest

from hoverfly.runtime.scheduler import DelayedQueue, LatencyConfig, RateScheduler


def test_tasks_run_at_their_rates() -> None:
    s = RateScheduler()
    calls: dict[str, list[float]] = {"ctl": [], "slam": []}
    s.add("ctl", 100.0, calls["ctl"].append)
    s.add("slam", 2.0, calls["slam"].append)
    for k in range(0, 4001):  # 10 s at 400 Hz
        s.tick(k / 400.0)
    assert s.runs("ctl") == 1001 and s.runs("slam") == 21
    assert calls["slam"][1] == pytest.approx(0.5)


def test_a_late_task_skips_ahead_instead_of_bursting() -> None:
    s = RateScheduler()
    s.add("x", 10.0, lambda t: None)
    s.tick(0.0)
    assert s.tick(5.0) == ["x"]
    assert s.tick(5.01) == []
    assert s.tick(5.1) == ["x"]


def test_scheduler_errors() -> None:
    s = RateScheduler()
    with pytest.raises(ValueError, match="rate_hz = 0"):
        s.add("x", 0.0, lambda t: None)
    s.add("x", 1.0, lambda t: None)
    with pytest.raises(ValueError, match="already scheduled"):
        s.add("x", 1.0, lambda t: None)
    with pytest.raises(KeyError, match="no task 'y'"):
        s.runs("y")


def test_fixed_latency_releases_in_time_order() -> None:
    q: DelayedQueue[str] = DelayedQueue(LatencyConfig("fixed", 0.5))
    q.run(1.0, lambda: "a")
    q.run(1.2, lambda: "b")
    assert q.pop_ready(1.49) == []
    assert q.pop_ready(1.5) == ["a"]
    assert q.pop_ready(10.0) == ["b"] and len(q) == 0


def test_measured_latency_is_the_compute_time() -> None:
    q: DelayedQueue[int] = DelayedQueue(LatencyConfig("measured", 0.0))

    def slow() -> int:
        time.sleep(0.02)
        return 1

    q.run(0.0, slow)
    assert q.latencies_s[0] >= 0.02
    assert q.pop_ready(0.0) == []
    assert q.pop_ready(q.latencies_s[0]) == [1]
    with pytest.raises(ValueError, match="mode = 'sometimes'"):
        LatencyConfig("sometimes")
