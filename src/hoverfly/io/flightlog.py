"""hoverfly flight logs: every sensor stream and the truth of one flight, in one text file.

The file is a CARMEN-style log (one message a line, fields then
``timestamp hostname logger_timestamp``), so its laser lines are standard
``ROBOTLASER1`` lines that CARMEN tools and hoverfly's replay path both read.
Line types (all SI units, body frame x forward, y left, z up)::

    # comment                       (the first line names the format version)
    PARAM name value                 run parameters: world, seed, laser geometry, ...
    ROBOTLASER1 ...                  laser scan; laser/robot pose fields hold the true
                                     planar pose (reference, as in corrected logs);
                                     the first `laser_deflected_beams` beams are deflected to the floor
    RAWIMU ax ay az gx gy gz t h t   accelerometer specific force (m/s^2), gyro (rad/s)
    ATTITUDE roll pitch t h t        the vehicle's onboard attitude estimate (rad)
    MOCAP x y z roll pitch yaw t h t motion-capture pose (m, rad)
    TRUTH x y z vx vy vz roll pitch yaw t h t   simulator truth
    COMMAND pitch roll thrust yaw_rate t h t    input u of paper eq. 1
    EVENT kind free text ... t h t   e.g. ``EVENT collision prism 'desk-3' (desk)``

The writer flushes at least once per simulated second, so a killed run leaves a log
that reads up to its last complete line; the reader drops an unterminated last line.
A path ending in ``.bz2`` is written bzip2-compressed (the run folders' ``flight.log.bz2``; each flush
ends a bz2 stream, so a killed run's file still decompresses up to it), one ending in ``.gz``
gzip-compressed (each flush a zlib sync point); the reader and every command that takes a log detect
the compression by content.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.carmen import CarmenFormatError, format_robotlaser1, parse_robotlaser1
from hoverfly.io.text import CompressedTextWriter, read_text_tolerant
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan, MocapSample

FloatArray = NDArray[np.float64]
FLIGHT_LOG_MAGIC = "# hoverfly flight log"
FORMAT_LINE = FLIGHT_LOG_MAGIC + " v1"
HOSTNAME = "hoverfly-sim"
FLIGHT_LOG_NAME = "flight.log.bz2"
# Older run folders hold flight.log.gz (gzip) or flight.log (plain); every reader takes all three.
FLIGHT_LOG_NAMES = (FLIGHT_LOG_NAME, "flight.log.gz", "flight.log")
# bz2 level 9 (900 kB blocks) gives 5.1x on a flight's text with a stream ended every simulated second
# (5.5x as one stream), against zlib level 1's 2.6x and level 6's 3.3x (20 s of hallways; docs/formats.md).
# It costs about 2 % of a core, in the writer's thread.
BZ2_LEVEL = 9
# zlib level of a flight log written to a ``.gz`` path.
GZIP_LEVEL = 1


class FlightLogError(ValueError):
    """A flight log that cannot be read; the message names the file and line."""


class FlightLogWriter:
    """Writes a flight log incrementally.  Use as a context manager, or call close()."""

    def __init__(
        self,
        path: str | Path,
        params: dict[str, str] | None = None,
        flush_every_s: float = 1.0,
        compresslevel: int | None = None,
    ) -> None:
        self.path = Path(path)
        self._f: IO[str] | CompressedTextWriter
        if self.path.name.endswith(".bz2"):
            level = BZ2_LEVEL if compresslevel is None else compresslevel
            self._f = CompressedTextWriter(self.path, level, kind="bz2")
        elif self.path.name.endswith(".gz"):
            level = GZIP_LEVEL if compresslevel is None else compresslevel
            self._f = CompressedTextWriter(self.path, level, kind="gzip")
        else:
            self._f = open(self.path, "w", buffering=1 << 16)
        self._f.write(FORMAT_LINE + "\n")
        for k, v in (params or {}).items():
            if any(c.isspace() for c in k):
                raise ValueError(f"flight log PARAM name {k!r} must not contain whitespace")
            self._f.write(f"PARAM {k} {v}\n")
        self._flush_every_s = flush_every_s
        self._last_flush_s = -np.inf
        self._f.flush()

    def _line(self, s: str, stamp_s: float) -> None:
        self._f.write(s)
        self._f.write("\n")
        if stamp_s - self._last_flush_s >= self._flush_every_s:
            self._f.flush()
            self._last_flush_s = stamp_s

    def _tail(self, stamp_s: float) -> str:
        return f" {stamp_s:.6f} {HOSTNAME} {stamp_s:.6f}"

    def scan(self, scan: LaserScan, true_pose_xyt: tuple[float, float, float], accuracy_m: float = 0.01) -> None:
        fov = scan.angle_increment_rad * (scan.n_beams - 1)
        line = format_robotlaser1(
            scan.ranges_m,
            scan.angle_min_rad,
            fov,
            scan.range_max_m,
            accuracy_m,
            true_pose_xyt,
            true_pose_xyt,
            scan.stamp_s,
            HOSTNAME,
        )
        self._line(line, scan.stamp_s)

    def imu(self, s: ImuSample) -> None:
        a, g = s.accel_mps2, s.gyro_radps
        self._line(
            f"RAWIMU {a[0]:.5f} {a[1]:.5f} {a[2]:.5f} {g[0]:.6f} {g[1]:.6f} {g[2]:.6f}" + self._tail(s.stamp_s),
            s.stamp_s,
        )

    def attitude(self, s: AttitudeSample) -> None:
        self._line(f"ATTITUDE {s.roll_rad:.6f} {s.pitch_rad:.6f}" + self._tail(s.stamp_s), s.stamp_s)

    def mocap(self, s: MocapSample) -> None:
        p, r = s.position_m, s.rpy_rad
        self._line(
            f"MOCAP {p[0]:.5f} {p[1]:.5f} {p[2]:.5f} {r[0]:.6f} {r[1]:.6f} {r[2]:.6f}" + self._tail(s.stamp_s),
            s.stamp_s,
        )

    def truth(self, stamp_s: float, position_m: FloatArray, velocity_mps: FloatArray, rpy_rad: FloatArray) -> None:
        p, v, r = position_m, velocity_mps, rpy_rad
        self._line(
            f"TRUTH {p[0]:.5f} {p[1]:.5f} {p[2]:.5f} {v[0]:.5f} {v[1]:.5f} {v[2]:.5f} "
            f"{r[0]:.6f} {r[1]:.6f} {r[2]:.6f}" + self._tail(stamp_s),
            stamp_s,
        )

    def command(self, c: Command) -> None:
        self._line(
            f"COMMAND {c.pitch_rad:.6f} {c.roll_rad:.6f} {c.thrust:.6f} {c.yaw_rate_radps:.6f}" + self._tail(c.stamp_s),
            c.stamp_s,
        )

    def event(self, stamp_s: float, kind: str, text: str) -> None:
        clean = " ".join(text.split())
        self._line(f"EVENT {kind} {clean}" + self._tail(stamp_s), stamp_s)
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


@dataclass
class FlightLog:
    """A flight log read back.  Arrays are stacked per stream, rows in file order."""

    params: dict[str, str] = field(default_factory=dict)
    scans: list[LaserScan] = field(default_factory=list)
    scan_true_pose: list[FloatArray] = field(default_factory=list)
    imu: list[ImuSample] = field(default_factory=list)
    attitude: list[AttitudeSample] = field(default_factory=list)
    mocap: list[MocapSample] = field(default_factory=list)
    truth_stamps_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    truth: FloatArray = field(default_factory=lambda: np.zeros((0, 9)))
    commands: list[Command] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    truncated: bool = False


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a flight log written by :class:`FlightLogWriter` (plain, bz2 or gzip)."""
    p = Path(path)
    if not p.exists():
        raise FlightLogError(f"{p}: no such flight log")
    out = FlightLog()
    truth_rows: list[list[float]] = []
    truth_t: list[float] = []
    try:
        text, cut = read_text_tolerant(p)
    except UnicodeDecodeError:
        raise FlightLogError(f"{p}:1: not a hoverfly flight log (not UTF-8 text)") from None
    out.truncated = cut
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    elif lines:
        lines.pop()  # an unterminated last line is a write cut short: drop it
        out.truncated = True
    if not lines or not lines[0].startswith(FLIGHT_LOG_MAGIC):
        raise FlightLogError(f"{p}:1: not a hoverfly flight log (expected {FORMAT_LINE!r})")
    n_deflected = 0
    for lineno, line in enumerate(lines, start=1):
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        kind = parts[0]
        where = f"{p}:{lineno}"
        try:
            if kind == "PARAM":
                if len(parts) < 2:
                    raise FlightLogError(f"{where}: PARAM without a name")
                out.params[parts[1]] = " ".join(parts[2:])
                if parts[1] == "laser_deflected_beams":
                    n_deflected = int(parts[2])
            elif kind == "ROBOTLASER1":
                c = parse_robotlaser1(parts, where)
                n = c.ranges_m.shape[0]
                mask = np.zeros(n, dtype=bool)
                mask[:n_deflected] = True
                out.scans.append(
                    LaserScan(
                        stamp_s=c.stamp_s,
                        angle_min_rad=c.angle_min_rad,
                        angle_increment_rad=c.angle_increment_rad,
                        range_min_m=float(out.params.get("laser_range_min_m", 0.0)),
                        range_max_m=c.range_max_m,
                        ranges_m=c.ranges_m,
                        deflected_mask=mask,
                        time_increment_s=float(out.params.get("laser_time_increment_s", 0.0)),
                    )
                )
                out.scan_true_pose.append(c.robot_pose)
            elif kind in ("RAWIMU", "ATTITUDE", "MOCAP", "TRUTH", "COMMAND"):
                nvals = {"RAWIMU": 6, "ATTITUDE": 2, "MOCAP": 6, "TRUTH": 9, "COMMAND": 4}[kind]
                if len(parts) != nvals + 4:
                    raise FlightLogError(
                        f"{where}: {kind} expects {nvals} values then timestamp hostname logger_timestamp, "
                        f"got {len(parts) - 1} fields"
                    )
                try:
                    v = [float(x) for x in parts[1 : nvals + 1]]
                    t = float(parts[nvals + 1])
                except ValueError:
                    raise FlightLogError(f"{where}: {kind} has a non-numeric value") from None
                if kind == "RAWIMU":
                    out.imu.append(ImuSample(t, np.array(v[:3]), np.array(v[3:])))
                elif kind == "ATTITUDE":
                    out.attitude.append(AttitudeSample(t, v[0], v[1]))
                elif kind == "MOCAP":
                    out.mocap.append(MocapSample(t, np.array(v[:3]), np.array(v[3:])))
                elif kind == "TRUTH":
                    truth_t.append(t)
                    truth_rows.append(v)
                else:
                    out.commands.append(Command(t, v[0], v[1], v[2], v[3]))
            elif kind == "EVENT":
                if len(parts) < 5:
                    raise FlightLogError(f"{where}: EVENT needs a kind and a timestamp")
                out.events.append((float(parts[-3]), parts[1], " ".join(parts[2:-3])))
            else:
                raise FlightLogError(f"{where}: unknown line type {kind!r}")
        except CarmenFormatError as e:
            raise FlightLogError(str(e)) from None
        except ValueError as e:
            if isinstance(e, FlightLogError):
                raise
            raise FlightLogError(f"{where}: {e}") from None
    out.truth_stamps_s = np.array(truth_t)
    out.truth = np.array(truth_rows).reshape(-1, 9)
    return out
