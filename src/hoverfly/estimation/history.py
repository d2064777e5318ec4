"""The EKF's state history: late measurements and delayed SLAM corrections.

Bachrach, He, Roy, "Autonomous Flight in Unknown Indoor Environments", §5.3: SLAM takes
1-2 s per scan, so its position corrections arrive long after the scan they are based on;
the correction retroactively modifies the corresponding state in the history and every
later state is recomputed from it, giving globally consistent estimates while the
real-time estimate is published without waiting.

:class:`StateHistory` keeps, for a horizon of ``HistoryConfig.horizon_s``, every input the
filter processed (IMU sample, attitude sample, pose, height, correction) in time order,
each with the filter snapshot taken right after it.  :class:`Estimator` (the object the
runtime calls) feeds the live :class:`~hoverfly.estimation.ekf.Ekf` and the history.  An
input stamped before the filter's clock (a scan-matcher pose that took its compute time,
a correction) is inserted at its stamp: the snapshot just before it is restored, the
input applied, and every later input re-run, each snapshot replaced.  The result is the
filter that would have had the input at its stamp in the first place, to round-off: the
same operations run in the same order.

A correction replaces the estimate (:meth:`Ekf.replace_pose`): the (x, y, yaw) at t is
set to the correction with its covariance (no cross-covariance), the velocity turns with
the yaw change and the scan matcher's odometry anchor moves by the same rigid motion, so
the re-run odometry poses stay consistent with the correction.  A correction (or late
input) older than the horizon, before the first stored state, or after the filter's clock
is refused: the call returns ``accepted=False`` with the reason (late data is a normal
event in a real-time system, not a programming error); malformed input raises ValueError.

Cost: the re-run is proportional to the inputs after t; it is one synchronous call the
runtime makes when the correction arrives (see docs/estimation.md for the measured cost).
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.estimation.ekf import (
    I_YAW,
    STAMP_TOLERANCE_S,
    AttitudeInput,
    CorrectionInput,
    Ekf,
    EkfInput,
    EkfSnapshot,
    HeightInput,
    ImuInput,
    Outcome,
    PoseInput,
    PoseLike,
)
from hoverfly.messages import AttitudeSample, ImuSample, StateEstimate
from hoverfly.transform import wrap_angle
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]
T = TypeVar("T")

_PRUNE_CHUNK = 256


@dataclass(frozen=True)
class HistoryConfig:
    """How far back (s) inputs and snapshots are kept for re-propagation."""

    horizon_s: float = 10.0

    def __post_init__(self) -> None:
        v = self.horizon_s
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 < v <= 600.0:
            raise ConfigError(f"{type(self).__name__}.horizon_s = {v!r}: must be a number in (0, 600] seconds")


@dataclass(frozen=True)
class CorrectionResult:
    """What :meth:`Estimator.correction` did.

    ``shift_xyt`` (3,) is the change of the present (x m, y m, yaw rad) estimate;
    ``delta_xyt`` (3,) the rigid world motion applied at ``stamp_s`` (zeros if refused);
    ``replayed_inputs`` the inputs re-run after it; ``compute_s`` the call's wall time.
    """

    accepted: bool
    reason: str
    stamp_s: float
    replayed_inputs: int = 0
    compute_s: float = 0.0
    shift_xyt: FloatArray = field(default_factory=lambda: np.zeros(3))
    delta_xyt: FloatArray = field(default_factory=lambda: np.zeros(3))


class StateHistory:
    """Time-ordered inputs, each with the filter snapshot right after it, kept for ``cfg.horizon_s``.

    Entry 0 is the base: its snapshot is the oldest state that can be restored (the
    initial state until pruning starts).  Entries with equal stamps keep their arrival order.
    """

    def __init__(self, cfg: HistoryConfig, initial: EkfSnapshot) -> None:
        self.cfg = cfg
        self._stamps: list[float] = [initial.stamp_s]
        self._records: list[EkfInput | None] = [None]
        self._snaps: list[EkfSnapshot] = [initial]

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def oldest_stamp_s(self) -> float:
        """Stamp of the oldest restorable state (s)."""
        return self._stamps[0]

    @property
    def newest_stamp_s(self) -> float:
        return self._stamps[-1]

    def append(self, record: EkfInput, snap: EkfSnapshot) -> None:
        self._stamps.append(record.stamp_s)
        self._records.append(record)
        self._snaps.append(snap)

    def insertion_index(self, stamp_s: float) -> int:
        """Where a record stamped ``stamp_s`` goes: after every record stamped at or before it."""
        return bisect.bisect_right(self._stamps, stamp_s)

    def snapshot(self, i: int) -> EkfSnapshot:
        return self._snaps[i]

    def records_from(self, i: int) -> list[EkfInput]:
        out = self._records[i:]
        assert all(r is not None for r in out), "the base entry is not replayable"
        return [r for r in out if r is not None]

    def splice(self, i: int, records: list[EkfInput], snaps: list[EkfSnapshot]) -> None:
        """Replace entries i.. by ``records`` with their ``snaps`` (the re-run)."""
        self._stamps[i:] = [r.stamp_s for r in records]
        self._records[i:] = list(records)
        self._snaps[i:] = snaps

    def prune(self, now_s: float) -> None:
        """Drop entries no longer needed for a horizon ending at ``now_s`` (in chunks, amortized O(1))."""
        j = bisect.bisect_right(self._stamps, now_s - self.cfg.horizon_s) - 1
        if j >= _PRUNE_CHUNK:
            del self._stamps[:j]
            del self._records[:j]
            del self._snaps[:j]


def _pose_now(ekf: Ekf) -> FloatArray:
    x = ekf.x
    return np.array([x[0], x[1], x[I_YAW]])


class Estimator:
    """The runtime's estimator: an :class:`Ekf` with a :class:`StateHistory`.

    Call :meth:`imu` for every IMU sample (in order: the IMU is the filter's clock),
    :meth:`attitude`, :meth:`pose`, :meth:`height` as their data arrive (late is fine, within
    the horizon), :meth:`correction` when SLAM reports, and :meth:`estimate` at any time.
    """

    def __init__(self, ekf: Ekf, cfg: HistoryConfig | None = None) -> None:
        if not isinstance(ekf, Ekf):
            raise ValueError(f"Estimator: ekf must be an Ekf, got {type(ekf).__name__}")
        self.ekf = ekf
        self.cfg = cfg or HistoryConfig()
        self.history = StateHistory(self.cfg, ekf.get_state())
        self.late_inputs = 0
        """Inputs inserted into the past (each a re-run)."""
        self.refused_inputs = 0
        """Late inputs refused (older than the horizon)."""
        self.replayed_inputs = 0
        """Inputs re-run in total."""

    @property
    def stamp_s(self) -> float:
        return self.ekf.stamp_s

    def _run(self, record: EkfInput) -> tuple[Outcome, int]:
        """Apply ``record`` now or at its stamp in the past; (its result, inputs re-run)."""
        outs, n = self._run_many([record])
        return outs[0], n

    def _run_many(self, records: list[EkfInput]) -> tuple[list[Outcome], int]:
        """Apply ``records`` at their stamps with at most one re-run of the later inputs; (their results in
        the given order, inputs re-run).  A record goes after every stored record stamped at or before it."""
        ekf = self.ekf
        h = self.history
        if len(records) == 1 and records[0].stamp_s >= ekf.stamp_s - STAMP_TOLERANCE_S:
            # The common case (every IMU sample): no re-run.
            out = ekf.apply(records[0])
            h.append(records[0], ekf.get_state())
            h.prune(ekf.stamp_s)
            return [out], 0
        order = sorted(range(len(records)), key=lambda k: records[k].stamp_s)
        recs = [records[k] for k in order]
        outs: dict[int, Outcome] = {}
        if recs[0].stamp_s >= ekf.stamp_s - STAMP_TOLERANCE_S:
            for k, r in zip(order, recs, strict=True):
                outs[k] = ekf.apply(r)
                h.append(r, ekf.get_state())
            h.prune(ekf.stamp_s)
            return [outs[k] for k in range(len(records))], 0
        i = h.insertion_index(recs[0].stamp_s)
        later = h.records_from(i)
        merged: list[EkfInput] = []
        slot: list[int] = []  # index into ``records`` of each merged entry, -1 for a stored one
        j = 0
        for k, r in zip(order, recs, strict=True):
            while j < len(later) and later[j].stamp_s <= r.stamp_s:
                merged.append(later[j])
                slot.append(-1)
                j += 1
            merged.append(r)
            slot.append(k)
        merged += later[j:]
        slot += [-1] * (len(later) - j)
        live = ekf.get_state()
        ekf.set_state(h.snapshot(i - 1))
        snaps = []
        try:
            for r, k in zip(merged, slot, strict=True):
                out = ekf.apply(r)
                snaps.append(ekf.get_state())
                if k >= 0:
                    outs[k] = out
        except Exception:
            ekf.set_state(live)
            raise
        h.splice(i, merged, snaps)
        h.prune(ekf.stamp_s)
        self.late_inputs += len(records)
        self.replayed_inputs += len(later)
        return [outs[k] for k in range(len(records))], len(later)

    def _late_reason(self, stamp_s: float) -> str:
        """Why an input at ``stamp_s`` cannot be applied ('' if it can)."""
        now = self.ekf.stamp_s
        if stamp_s < now - self.cfg.horizon_s:
            return (
                f"stamp {stamp_s:.6f} s is {now - stamp_s:.3f} s before the filter time {now:.6f} s, "
                f"older than the history horizon of {self.cfg.horizon_s} s"
            )
        if stamp_s < self.history.oldest_stamp_s:
            return f"stamp {stamp_s:.6f} s is before the oldest stored state ({self.history.oldest_stamp_s:.6f} s)"
        return ""

    # -------------------------------------------------------------- runtime calls

    def imu(self, s: ImuSample) -> None:
        """Predict with an IMU sample; samples must come in time order."""
        m = ImuInput.from_sample(s)
        if m.stamp_s < self.ekf.stamp_s - STAMP_TOLERANCE_S:
            raise ValueError(
                f"ImuSample.stamp_s = {m.stamp_s:.9f} s is before the filter time {self.ekf.stamp_s:.9f} s: "
                "IMU samples drive the filter's clock and must come in time order"
            )
        self._run(m)

    def _late_ok(self, stamp_s: float) -> bool:
        if stamp_s >= self.ekf.stamp_s - STAMP_TOLERANCE_S or not self._late_reason(stamp_s):
            return True
        self.refused_inputs += 1
        return False

    def attitude(self, a: AttitudeSample) -> bool:
        """Take an onboard attitude sample; False if refused as too old."""
        m = AttitudeInput.from_sample(a)
        if not self._late_ok(m.stamp_s):
            return False
        self._run(m)
        return True

    def pose(self, m: PoseLike, new_keyframe: bool = False) -> bool:
        """Fuse a scan-matcher pose (see :class:`PoseInput`); True if accepted."""
        p = PoseInput.from_match(m, new_keyframe)
        if not self._late_ok(p.stamp_s):
            return False
        return self._run(p)[0].accepted

    def scan(
        self,
        pose: PoseLike | None,
        height: tuple[float, float, float] | None,
        new_keyframe: bool = False,
    ) -> tuple[bool, bool]:
        """A scan's results together: its scan-matcher pose (as :meth:`pose`) and its laser height
        (stamp_s, height_m, var_m2) (as :meth:`height`), either may be None, inserted at their stamps
        with one re-run of the later inputs instead of one each; (pose accepted, height accepted)."""
        records: list[EkfInput] = []
        if pose is not None:
            p = PoseInput.from_match(pose, new_keyframe)
            if self._late_ok(p.stamp_s):
                records.append(p)
        if height is not None:
            hm = HeightInput(*height)
            if self._late_ok(hm.stamp_s):
                records.append(hm)
        if not records:
            return False, False
        outs, _ = self._run_many(records)
        pose_ok = height_ok = False
        for r, o in zip(records, outs, strict=True):
            if isinstance(r, PoseInput):
                pose_ok = o.accepted
            else:
                height_ok = o.accepted
        return pose_ok, height_ok

    def height(self, stamp_s: float, height_m: float, var_m2: float) -> bool:
        """Fuse a laser height (see :class:`HeightInput`); True if accepted."""
        m = HeightInput(stamp_s, height_m, var_m2)
        if not self._late_ok(m.stamp_s):
            return False
        return self._run(m)[0].accepted

    def correction(self, stamp_s: float, pose_xyt: ArrayLike, cov: ArrayLike) -> CorrectionResult:
        """Replace the pose at ``stamp_s`` (past or now) by a SLAM correction of the laser pose (3,)
        world with covariance (3, 3), and re-run everything after it (paper §5.3)."""
        t0 = time.perf_counter()
        m = CorrectionInput(stamp_s, np.asarray(pose_xyt), np.asarray(cov))
        t = m.stamp_s
        now = self.ekf.stamp_s
        if t > now + STAMP_TOLERANCE_S:
            return CorrectionResult(
                False, f"stamp {t:.6f} s is after the filter time {now:.6f} s (a correction from the future)", t
            )
        reason = self._late_reason(t)
        if reason:
            return CorrectionResult(False, reason, t, compute_s=time.perf_counter() - t0)
        before = _pose_now(self.ekf)
        out, n = self._run(m)
        shift = _pose_now(self.ekf) - before
        shift[2] = wrap_angle(float(shift[2]))
        assert out.delta_xyt is not None
        return CorrectionResult(True, "", t, n, time.perf_counter() - t0, shift, out.delta_xyt)

    def roll_pitch_at(self, stamp_s: float) -> tuple[float, float]:
        """Roll and pitch (rad) the filter used at ``stamp_s`` (the stored state at or just before it; the
        present one if ``stamp_s`` is now or later), e.g. to tilt-correct the height of a late scan."""
        if stamp_s >= self.ekf.stamp_s:
            return self.ekf.roll_pitch_rad
        i = max(self.history.insertion_index(stamp_s) - 1, 0)
        s = self.history.snapshot(i)
        return s.roll_rad, s.pitch_rad

    def _at(self, stamp_s: float, read: Callable[[Ekf], T]) -> T | None:
        """``read(ekf)`` on the stored state at or just before ``stamp_s`` (the live filter if ``stamp_s`` is
        now or later); None if nothing is stored that early.  The live state is restored afterwards."""
        ekf = self.ekf
        if stamp_s >= ekf.stamp_s:
            return read(ekf)
        i = self.history.insertion_index(stamp_s) - 1
        if i < 0:
            return None
        live = ekf.get_state()
        ekf.set_state(self.history.snapshot(i))
        try:
            return read(ekf)
        finally:
            ekf.set_state(live)

    def odom_pose_at(self, stamp_s: float) -> tuple[FloatArray, FloatArray] | None:
        """The filter's prediction of the scan-matcher pose (3,) odometry frame and its covariance (3, 3)
        at the stored state at or just before ``stamp_s`` (now if ``stamp_s`` is now or later), as
        :meth:`Ekf.predicted_odom_pose`; None before the odometry frame is anchored or if nothing is stored
        that early."""
        return self._at(stamp_s, lambda ekf: ekf.predicted_odom_pose())

    def laser_pose_at(self, stamp_s: float) -> FloatArray | None:
        """The filter's laser pose (3,) world at the stored state at or just before ``stamp_s`` (now if
        ``stamp_s`` is now or later); None if nothing is stored that early."""
        return self._at(stamp_s, lambda ekf: ekf.laser_pose_xyt())

    def estimate(self) -> StateEstimate:
        return self.ekf.estimate()
