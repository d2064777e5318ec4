"""Injected SLAM faults (runtime/slam.py): stall, crash and latency spike, inline and in the worker process.

The RBPF is replaced by a stub that answers every scan with a result (its pose is the scan's
index), so the release times follow from the latency and the faults alone; the worker is forked
after the stub is in place, so it runs the stub too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hoverfly.messages import LaserScan
from hoverfly.runtime import slam as slam_mod
from hoverfly.runtime.slam import SlamConfig, SlamFaults, SlamModule, SlamResult, SlamWorker, SlamWorkerError
from hoverfly.sim.config import FaultKind, FaultSpec

RATE_HZ = 10.0
DELAY_S = 1.0


class StubCore:
    """Answers every offered scan: pose (index, 0, 0)."""

    def __init__(self, cfg: SlamConfig, initial_laser_pose_xyt: np.ndarray) -> None:
        self.cfg = cfg
        self.n_processed = 0

    def offer(self, scan: LaserScan, odom: np.ndarray, roll: float, pitch: float) -> SlamResult:
        k = self.n_processed
        self.n_processed += 1
        return SlamResult(k, scan.stamp_s, np.array([float(k), 0.0, 0.0]), np.eye(3), 0.0)


@pytest.fixture(autouse=True)
def stub_core(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(slam_mod, "SlamCore", StubCore)


def scan(t: float) -> LaserScan:
    return LaserScan(t, -1.0, 0.01, 0.1, 30.0, np.full(201, 5.0), np.zeros(201, dtype=bool))


def fly(module: SlamModule | SlamWorker, until_s: float) -> tuple[dict[float, float], list[tuple[float, float | None]]]:
    """Offer a scan every 0.1 s and ask for results every 0.05 s: {scan stamp: release time}, and the
    oldest unanswered stamp at each ask."""
    released: dict[float, float] = {}
    silent: list[tuple[float, float | None]] = []
    try:
        for i in range(round(until_s * 2 * RATE_HZ)):
            t = i / (2 * RATE_HZ)
            if i % 2 == 0:
                module.offer(scan(t), np.zeros(3), 0.0, 0.0)
            for r in module.ready(t):
                released[round(r.stamp_s, 6)] = t
            silent.append((t, module.oldest_unanswered_s()))
    finally:
        module.close()
    return released, silent


def make(kind: type, *faults: FaultSpec) -> SlamModule | SlamWorker:
    cfg = SlamConfig(run_in="worker" if kind is SlamWorker else "inline")
    return kind(cfg, np.zeros(3), SlamFaults.from_specs(faults))


@pytest.mark.parametrize("kind", [SlamModule, SlamWorker])
def test_a_latency_spike_delays_only_the_results_of_its_window(kind: type) -> None:
    spike = FaultSpec(FaultKind.SLAM_LATENCY_SPIKE, 2.0, 1.0, latency_s=2.5)
    released, _ = fly(make(kind, spike), 8.0)
    for stamp, t in released.items():
        late = t - stamp
        want = DELAY_S + (2.5 if 2.0 <= stamp < 3.0 else 0.0)
        assert late == pytest.approx(want, abs=0.051), (stamp, t)
    assert len(released) == 70  # every scan up to 6.95 s - 1 s answered (the spiked ones by 5.5 s)


@pytest.mark.parametrize("kind", [SlamModule, SlamWorker])
def test_a_stall_releases_nothing_and_answers_its_scans_when_it_ends(kind: type) -> None:
    stall = FaultSpec(FaultKind.SLAM_STALL, 2.0, 3.0)
    released, silent = fly(make(kind, stall), 8.0)
    assert not any(2.0 <= t < 5.0 for t in released.values())
    # Results due in the stall come at its end; scans offered in it are answered then at the earliest.
    for stamp, t in released.items():
        due = stamp + DELAY_S
        assert t == pytest.approx(max(due, 5.0) if 2.0 <= due < 5.0 else due, abs=0.051), stamp
    # While it stalls the oldest unanswered scan is the first one offered in it.
    during = [old for t, old in silent if 2.5 <= t < 5.0]
    assert during and all(old == pytest.approx(2.0) for old in during)
    assert all(old is None or t - old <= DELAY_S + 0.5 for t, old in silent if t >= 5.1)


def test_worker_and_inline_release_the_same_results_under_faults() -> None:
    faults = (
        FaultSpec(FaultKind.SLAM_STALL, 1.0, 1.5),
        FaultSpec(FaultKind.SLAM_LATENCY_SPIKE, 3.0, 1.0, latency_s=1.5),
    )
    a, sa = fly(make(SlamModule, *faults), 6.0)
    b, sb = fly(make(SlamWorker, *faults), 6.0)
    assert a == b and len(a) > 30
    assert sa == sb  # only the stall leaves scans unanswered, the same ones in both modes
    assert [t for t, old in sa if old is not None] == pytest.approx([t for t, _ in sa if 1.0 <= t < 2.5])


def test_an_injected_crash_kills_the_worker_process() -> None:
    w = make(SlamWorker, FaultSpec(FaultKind.SLAM_CRASH, 1.0, 1.0))
    assert isinstance(w, SlamWorker)
    proc = w._proc
    with pytest.raises(SlamWorkerError, match="crashed at t = 1 s"):
        fly(w, 3.0)
    assert not proc.is_alive() and proc.exitcode == -9
    assert w.best_trajectory().shape == (0, 3)


def test_a_worker_that_dies_on_its_own_is_reported_at_the_next_call() -> None:
    w = make(SlamWorker)
    assert isinstance(w, SlamWorker)
    w.offer(scan(0.0), np.zeros(3), 0.0, 0.0)
    w._proc.kill()
    w._proc.join(5.0)
    with pytest.raises(SlamWorkerError, match="ended unexpectedly"):
        w.ready(0.05)
    w.close()


def test_a_hung_worker_is_killed_after_the_timeout() -> None:
    import os
    import signal

    w = SlamWorker(SlamConfig(worker_timeout_s=0.3), np.zeros(3))
    assert w._proc.pid is not None
    os.kill(w._proc.pid, signal.SIGSTOP)  # the worker stops answering (but lives)
    for i in range(20):
        w.offer(scan(i * 0.1), np.zeros(3), 0.0, 0.0)
    with pytest.raises(SlamWorkerError, match=r"did not answer for 0\.3 s"):
        w.ready(5.0)
    assert not w._proc.is_alive()
    w.close()


def test_slam_faults_come_from_the_runtime_kinds_only() -> None:
    f = SlamFaults.from_specs(
        [
            FaultSpec(FaultKind.LASER_DROPOUT, 1.0, 1.0),
            FaultSpec(FaultKind.SLAM_STALL, 2.0, 1.0),
            FaultSpec(FaultKind.SLAM_CRASH, 7.0, 1.0),
            FaultSpec(FaultKind.SLAM_CRASH, 5.0, 1.0),
        ]
    )
    assert f.stalls_s == ((2.0, 3.0),) and f.crash_s == 5.0 and not f.spikes_s
    assert f.stall_end(2.5) == 3.0 and f.stall_end(3.0) is None
    assert not SlamFaults.from_specs([FaultSpec(FaultKind.GUST, 1.0, 1.0)])
    assert math.isinf(SlamFaults().crash_s)
