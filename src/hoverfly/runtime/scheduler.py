"""A simulated clock's rate scheduler and the latency model of asynchronous modules.

The real-time level runs each module at its own rate (paper Figure 3): sensors arrive
as events, the controller and the high-level modules are due at fixed rates.  Modules
that take compute time (scan matching now, SLAM and planning later) deliver their
result after a latency: a fixed delay, or the compute time actually measured, so a
slow module is late in simulated time exactly as it would be on the vehicle.  Nothing
here ever waits: results that are not ready yet simply stay queued.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class _Task:
    name: str
    period_s: float
    next_s: float
    fn: Callable[[float], None]
    runs: int = 0


class RateScheduler:
    """Calls each registered task at its rate as simulated time advances.

    ``tick(t)`` runs every task whose next time has come (a task that fell behind runs
    once and skips ahead: no catch-up bursts), in registration order.
    """

    def __init__(self) -> None:
        self._tasks: list[_Task] = []

    def add(self, name: str, rate_hz: float, fn: Callable[[float], None], start_s: float = 0.0) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"task {name!r}: rate_hz = {rate_hz}: must be a positive number")
        if any(t.name == name for t in self._tasks):
            raise ValueError(f"task {name!r} is already scheduled")
        self._tasks.append(_Task(name, 1.0 / rate_hz, start_s, fn))

    def tick(self, t: float) -> list[str]:
        ran: list[str] = []
        for task in self._tasks:
            if t + 1e-9 >= task.next_s:
                task.fn(t)
                task.runs += 1
                ran.append(task.name)
                task.next_s += task.period_s
                if task.next_s <= t:
                    task.next_s = t + task.period_s
        return ran

    def runs(self, name: str) -> int:
        for task in self._tasks:
            if task.name == name:
                return task.runs
        raise KeyError(f"no task {name!r}; scheduled: {[t.name for t in self._tasks]}")


@dataclass(frozen=True)
class LatencyConfig:
    """How late an asynchronous module's result arrives: ``mode`` 'fixed' (``delay_s``) or
    'measured' (the wall-clock compute time of the call, times ``measured_scale``, plus ``delay_s``)."""

    mode: str = "fixed"
    delay_s: float = 0.005
    measured_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in ("fixed", "measured"):
            raise ValueError(f"LatencyConfig.mode = {self.mode!r}: must be 'fixed' or 'measured'")
        if not (self.delay_s >= 0 and math.isfinite(self.delay_s)):
            raise ValueError(f"LatencyConfig.delay_s = {self.delay_s}: must be >= 0")
        if not (self.measured_scale >= 0 and math.isfinite(self.measured_scale)):
            raise ValueError(f"LatencyConfig.measured_scale = {self.measured_scale}: must be >= 0")


@dataclass(order=True)
class _Item(Generic[T]):
    ready_s: float
    seq: int
    value: T = field(compare=False)


class DelayedQueue(Generic[T]):
    """Results of an asynchronous module, each released at its ready time."""

    def __init__(self, cfg: LatencyConfig | None = None) -> None:
        self.cfg = cfg or LatencyConfig()
        self._heap: list[_Item[T]] = []
        self._seq = itertools.count()
        self.latencies_s: list[float] = []

    def delay_s(self, compute_s: float) -> float:
        """How late a result computed in ``compute_s`` of wall time arrives (see :class:`LatencyConfig`)."""
        return self.cfg.delay_s + (compute_s * self.cfg.measured_scale if self.cfg.mode == "measured" else 0.0)

    def push(self, t_s: float, value: T, compute_s: float, extra_s: float = 0.0) -> float:
        """Queue ``value``, computed from the data of time ``t_s`` in ``compute_s``, ``extra_s`` later than
        its latency (an injected delay); returns its delay."""
        delay = self.delay_s(compute_s) + max(0.0, extra_s)
        self.latencies_s.append(delay)
        heapq.heappush(self._heap, _Item(t_s + delay, next(self._seq), value))
        return delay

    def run(self, t_s: float, fn: Callable[[], T]) -> T:
        """Run ``fn`` now (its input is the data of time ``t_s``) and queue its result for when it is ready."""
        w = time.perf_counter()
        value = fn()
        self.push(t_s, value, time.perf_counter() - w)
        return value

    def pop_ready(self, now_s: float) -> list[T]:
        out: list[T] = []
        while self._heap and self._heap[0].ready_s <= now_s + 1e-12:
            out.append(heapq.heappop(self._heap).value)
        return out

    def __len__(self) -> int:
        return len(self._heap)
