"""Scheduled faults in a simulated flight: what each does to the sensor stream and the vehicle.

A fault is a :class:`~hoverfly.sim.config.FaultSpec` (kind, start_s, duration_s and the
kind's parameters) in ``SimConfig.faults``.  They come from any config layer, so a fault file
is a YAML file given as ``--config faults.yaml`` holding ``sim: {faults: [...]}``, or, for
the library, a file with a top-level ``faults:`` list read by :func:`load_fault_file`::

    faults:
      - {kind: laser_dropout, start_s: 10.0, duration_s: 2.0}
      - {kind: laser_blocked_sector, start_s: 5.0, duration_s: 3.0, sector_min_rad: -0.5, sector_max_rad: 0.5}
      - {kind: imu_bias_jump, start_s: 20.0, duration_s: .inf, accel_bias_mps2: [0.3, 0.0, 0.0]}
      - {kind: thrust_loss, start_s: 30.0, duration_s: 1.0, thrust_fraction: 0.6}

Times are flight time (s after the start).  A fault acts on samples stamped in
[start_s, start_s + duration_s): a scan by the start of its sweep.  The simulator applies:

* ``laser_dropout``: no scan is delivered;
* ``laser_no_return``: each scan is delivered with every range +inf (no returns);
* ``laser_blocked_sector``: beams whose body-frame angle lies in [sector_min_rad,
  sector_max_rad] return nothing (something over the window); the deflected beams are
  blocked too if their angles fall in the sector;
* ``imu_bias_jump``: ``accel_bias_mps2`` and ``gyro_bias_radps`` added to every IMU sample;
* ``attitude_glitch``: ``roll_offset_rad`` and ``pitch_offset_rad`` added to the onboard
  attitude estimate;
* ``gust``: ``accel_world_mps2`` added to the vehicle's acceleration;
* ``thrust_loss``: the rotors produce ``thrust_fraction`` of the thrust of their command.

The ``slam_*`` kinds (stall, crash, latency spike) are the runtime's (``runtime/``, wired by
whoever runs SLAM); the simulator ignores them and does not log them.  The simulator logs
``EVENT fault_start <kind> <parameters>`` and ``EVENT fault_end <kind>`` at each fault's
start and end (:meth:`FaultSchedule.transitions`); overlapping faults of one kind add up.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.messages import AttitudeSample, ImuSample, LaserScan
from hoverfly.sim.config import FaultKind, FaultSpec
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]


class FaultSchedule:
    """The simulator's faults of a flight (runtime kinds dropped), with flight start ``t0_s``."""

    def __init__(self, faults: tuple[FaultSpec, ...], t0_s: float = 0.0) -> None:
        self.faults = tuple(f for f in faults if not f.runtime)
        self.t0_s = t0_s
        # (time, is_start, index) of every start and end, in time order (ends first at a tie).
        marks = [(t0_s + f.start_s, 1, i) for i, f in enumerate(self.faults)]
        marks += [(t0_s + f.end_s, 0, i) for i, f in enumerate(self.faults) if np.isfinite(f.end_s)]
        self._marks = sorted(marks)
        self._next = 0

    def __bool__(self) -> bool:
        return bool(self.faults)

    def active(self, kind: FaultKind, t_s: float) -> list[FaultSpec]:
        """The faults of ``kind`` acting at stamp ``t_s`` (absolute, as the samples are stamped)."""
        rel = t_s - self.t0_s
        return [f for f in self.faults if f.kind is kind and f.active(rel)]

    def transitions(self, t_s: float) -> list[tuple[float, str, str]]:
        """The (stamp, event kind, text) of every start or end at or before ``t_s`` not yet returned."""
        out = []
        while self._next < len(self._marks) and self._marks[self._next][0] <= t_s:
            t, start, i = self._marks[self._next]
            f = self.faults[i]
            out.append((t, "fault_start", f.describe()) if start else (t, "fault_end", f.kind.value))
            self._next += 1
        return out


def scan_faults(scan: LaserScan, schedule: FaultSchedule, sweep_start_s: float | None = None) -> LaserScan | None:
    """``scan`` as the active laser faults leave it: None if dropped, else with ranges blanked.

    The faults act by ``sweep_start_s``, the true start of the sweep (default: the scan's
    stamp, which stamp jitter may move).
    """
    t = scan.stamp_s if sweep_start_s is None else sweep_start_s
    if schedule.active(FaultKind.LASER_DROPOUT, t):
        return None
    if schedule.active(FaultKind.LASER_NO_RETURN, t):
        return dataclasses.replace(scan, ranges_m=np.full(scan.n_beams, np.inf))
    sectors = schedule.active(FaultKind.LASER_BLOCKED_SECTOR, t)
    if not sectors:
        return scan
    angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(scan.n_beams)
    r = np.array(scan.ranges_m, dtype=np.float64)
    for f in sectors:
        r[(angles >= f.sector_min_rad) & (angles <= f.sector_max_rad)] = np.inf
    return dataclasses.replace(scan, ranges_m=r)


def imu_faults(s: ImuSample, schedule: FaultSchedule) -> ImuSample:
    """``s`` with the active IMU bias jumps added."""
    jumps = schedule.active(FaultKind.IMU_BIAS_JUMP, s.stamp_s)
    if not jumps:
        return s
    a = np.sum([f.accel_bias_mps2 for f in jumps], axis=0)
    g = np.sum([f.gyro_bias_radps for f in jumps], axis=0)
    return ImuSample(s.stamp_s, s.accel_mps2 + a, s.gyro_radps + g)


def attitude_faults(s: AttitudeSample, schedule: FaultSchedule) -> AttitudeSample:
    """``s`` with the active attitude-estimate glitches added."""
    glitches = schedule.active(FaultKind.ATTITUDE_GLITCH, s.stamp_s)
    if not glitches:
        return s
    return AttitudeSample(
        s.stamp_s,
        s.roll_rad + sum(f.roll_offset_rad for f in glitches),
        s.pitch_rad + sum(f.pitch_offset_rad for f in glitches),
    )


def vehicle_faults(t_s: float, schedule: FaultSchedule) -> tuple[tuple[float, float, float], float]:
    """(extra world acceleration m/s^2, thrust fraction) of the active gusts and thrust losses at ``t_s``."""
    gusts = schedule.active(FaultKind.GUST, t_s)
    a = tuple(float(v) for v in np.sum([f.accel_world_mps2 for f in gusts], axis=0)) if gusts else (0.0, 0.0, 0.0)
    frac = 1.0
    for f in schedule.active(FaultKind.THRUST_LOSS, t_s):
        frac *= f.thrust_fraction
    return (a[0], a[1], a[2]), frac


def load_fault_file(path: str | Path) -> tuple[FaultSpec, ...]:
    """The faults of a YAML file with a top-level ``faults:`` list (see the module docstring).

    Errors are :class:`ConfigError` naming the file and the entry.
    """
    from hoverfly.config import from_dict, read_yaml_file

    data = read_yaml_file(path)
    unknown = sorted(set(data) - {"faults"})
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; a fault file holds one list, 'faults'")
    entries = data.get("faults") or []
    if not isinstance(entries, list):
        raise ConfigError(f"{path}: faults: expected a list of mappings, got {entries!r}")
    return tuple(from_dict(FaultSpec, e, f"{path}: faults[{i}]") for i, e in enumerate(entries))
