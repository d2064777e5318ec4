"""TUM RGB-D trajectory files, as read by evo: ``timestamp tx ty tz qx qy qz qw`` per line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hoverfly.io.atomic import atomic_path
from hoverfly.transform import quat_from_rpy, rpy_from_quat

FloatArray = NDArray[np.float64]


class TumFormatError(ValueError):
    """A TUM file line that cannot be read; names the file and line."""


@dataclass(frozen=True)
class Trajectory:
    """Stamped 3D poses: ``stamps_s`` (N,), ``positions_m`` (N, 3), ``rpy_rad`` (N, 3)."""

    stamps_s: FloatArray
    positions_m: FloatArray
    rpy_rad: FloatArray

    def __post_init__(self) -> None:
        n = self.stamps_s.shape[0]
        if self.positions_m.shape != (n, 3) or self.rpy_rad.shape != (n, 3):
            raise ValueError(
                f"Trajectory: stamps_s {self.stamps_s.shape}, positions_m {self.positions_m.shape} and "
                f"rpy_rad {self.rpy_rad.shape} must be (N,), (N, 3), (N, 3)"
            )

    def __len__(self) -> int:
        return int(self.stamps_s.shape[0])


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write a trajectory in TUM format (quaternion as qx qy qz qw)."""
    q = quat_from_rpy(traj.rpy_rad)
    data = np.column_stack([traj.stamps_s, traj.positions_m, q])
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        np.savetxt(f, data, fmt=["%.6f"] + ["%.6f"] * 3 + ["%.9f"] * 4)


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory; comment lines start with '#'."""
    p = Path(path)
    rows: list[list[float]] = []
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise TumFormatError(f"{p}: no such file") from None
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != 8:
            raise TumFormatError(f"{p}:{lineno}: expected 8 values (t tx ty tz qx qy qz qw), got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise TumFormatError(f"{p}:{lineno}: non-numeric value in {s!r}") from None
    a = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return Trajectory(a[:, 0].copy(), a[:, 1:4].copy(), rpy_from_quat(a[:, 4:8]).reshape(-1, 3))


def write_tum_xyt(path: str | Path, stamps_s: FloatArray, xyt: FloatArray, sort: bool = False) -> None:
    """Write planar poses ``xyt`` (N, 3: x, y, yaw) at z = 0 as a TUM file (``sort``: by stamp, stably)."""
    xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
    stamps = np.asarray(stamps_s, dtype=np.float64)
    order = np.argsort(stamps, kind="stable") if sort else np.arange(xyt.shape[0])
    n = xyt.shape[0]
    pos = np.column_stack([xyt[:, 0], xyt[:, 1], np.zeros(n)])[order]
    rpy = np.column_stack([np.zeros(n), np.zeros(n), xyt[:, 2]])[order]
    write_tum(path, Trajectory(stamps[order], pos, rpy))
