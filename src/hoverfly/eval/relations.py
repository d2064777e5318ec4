"""Relation-based SLAM error of Kümmerle et al., "On measuring the accuracy of SLAM algorithms",
Autonomous Robots 27(4), 2009: relations files, SE(2) interpolation of a stamped trajectory,
and relations sampled from a reference trajectory where a log has no relations file.

A relation (t1, t2, d_ref) is the reference motion d_ref (x m, y m, yaw rad, in the frame of
the pose at t1) from the robot's pose at t1 to its pose at t2.  The estimate's motion is
d_est = x(t1)^-1 (+) x(t2), with x(t) the estimated trajectory interpolated at t; the error
is e = d_ref^-1 (+) d_est, reported as |e_xy| (m) and |e_theta| (deg), mean and standard
deviation over the relations used.  Relations with an end outside the trajectory's time
span are skipped and counted (``relations_skipped``).

Interpolation (:func:`interpolate_se2`): linear in x, y and in the wrapped heading
difference between the two stamped poses that bracket t (sorted by time first: the logs
hold scans out of time order).  With ``match_tolerance_s`` the relation error instead uses
only relations whose both ends lie within that tolerance of a trajectory stamp, taking
those poses as they are (Kümmerle's own evaluation of a pose graph with the relation
stamps among its nodes).

Sampling (:func:`sample_relations`), documented as "sampled from the reference": for every
scan i and every offset k in ``offsets`` (default 1, 2, 5, 10, 20, 50, 100 scans), the
pair (i, i + k) with the reference motion between them; that mixes local (one step) and
long-range (up to a hundred scans, tens of metres) relations, as Kümmerle's hand-made
relations do.

Near pairs (:func:`near_pairs`, :func:`sample_near_relations`), documented as "sampled near
pairs": every pair of scans (i, j), i < j, whose reference positions are at most
``max_distance_m`` (default 1 m) apart.  That is how Kümmerle's Intel relations are made (all
of them join nearby poses, a few seconds apart along the path or revisits; docs/results.md has
the counts); a slow bend between poses tens of metres apart, which the (i, i + k) sampling
punishes, does not enter.

Relations file format (one relation per line; runs of spaces allowed; ``#`` comments)::

    t1 t2 x y z roll pitch yaw
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.eval.trajectory import relative_errors
from hoverfly.transform import se2_relative, wrap_angle

FloatArray = NDArray[np.float64]
DEFAULT_OFFSETS = (1, 2, 5, 10, 20, 50, 100)

__all__ = [
    "DEFAULT_OFFSETS",
    "RelationErrors",
    "Relations",
    "RelationsFormatError",
    "interpolate_se2",
    "near_pair_errors",
    "near_pairs",
    "read_relations",
    "relation_errors",
    "sample_near_relations",
    "sample_relations",
]


class RelationsFormatError(ValueError):
    """A malformed line in a relations file (the message names file and line)."""


@dataclass(frozen=True)
class Relations:
    """K relations: stamps ``t1_s`` (K,), ``t2_s`` (K,) and reference motions ``rel_xyt`` (K, 3)
    (x m, y m, theta rad in the frame of the pose at t1); ``kind`` is "file" or "sampled from the reference"."""

    t1_s: FloatArray
    t2_s: FloatArray
    rel_xyt: FloatArray
    kind: str = "file"

    def __len__(self) -> int:
        return int(self.t1_s.shape[0])

    def shifted(self, offset_s: float) -> Relations:
        """The same relations with ``offset_s`` subtracted from both stamps (relation time -> log time)."""
        return Relations(self.t1_s - offset_s, self.t2_s - offset_s, self.rel_xyt, self.kind)


def read_relations(path: str | Path) -> Relations:
    """Read a relations file (``t1 t2 x y z roll pitch yaw`` per line); z, roll and pitch are ignored.

    Raises FileNotFoundError if there is no such file and RelationsFormatError naming file
    and line for a line that does not hold 8 numbers.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such relations file")
    rows: list[list[float]] = []
    with open(p, errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            if len(parts) != 8:
                raise RelationsFormatError(
                    f"{p}:{lineno}: expected 8 values 't1 t2 x y z roll pitch yaw', got {len(parts)}: {line.strip()!r}"
                )
            try:
                v = [float(s) for s in parts]
            except ValueError:
                raise RelationsFormatError(f"{p}:{lineno}: non-numeric value in {line.strip()!r}") from None
            if not all(math.isfinite(x) for x in v):
                raise RelationsFormatError(f"{p}:{lineno}: non-finite value in {line.strip()!r}")
            rows.append(v)
    a = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return Relations(a[:, 0].copy(), a[:, 1].copy(), a[:, [2, 3, 7]].copy(), "file")


def _stamped(stamps_s: ArrayLike, xyt: ArrayLike) -> tuple[FloatArray, FloatArray]:
    t = np.asarray(stamps_s, dtype=np.float64)
    x = np.asarray(xyt, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"trajectory: expected (N, 3) poses (x, y, theta), got shape {x.shape}")
    if t.shape != (x.shape[0],):
        raise ValueError(f"trajectory: stamps_s has shape {t.shape}, poses {x.shape}: need (N,) and (N, 3)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise ValueError("trajectory: stamps or poses contain NaN or inf")
    order = np.argsort(t, kind="stable")
    return t[order], x[order]


def interpolate_se2(stamps_s: ArrayLike, xyt: ArrayLike, query_s: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Poses (Q, 3) of the trajectory ``xyt`` (N, 3) at ``stamps_s`` (N,) interpolated at ``query_s`` (Q,),
    and a mask (Q,) of the queries inside the trajectory's time span (outside: NaN poses).

    Linear in position and in the wrapped heading difference between the bracketing poses;
    stamps need not be sorted.
    """
    t, x = _stamped(stamps_s, xyt)
    q = np.asarray(query_s, dtype=np.float64).reshape(-1)
    out = np.full((q.shape[0], 3), np.nan)
    inside = (q >= t[0]) & (q <= t[-1]) if t.size else np.zeros(q.shape[0], dtype=bool)
    if not inside.any():
        return out, inside
    qi = q[inside]
    hi = np.clip(np.searchsorted(t, qi, side="right"), 1, max(t.size - 1, 1))
    lo = hi - 1
    if t.size == 1:
        out[inside] = x[0]
        return out, inside
    dt = t[hi] - t[lo]
    a = np.where(dt > 0.0, (qi - t[lo]) / np.where(dt > 0.0, dt, 1.0), 0.0)
    a = np.clip(a, 0.0, 1.0)
    dth = wrap_angle(x[hi, 2] - x[lo, 2])
    res = np.column_stack(
        [
            x[lo, 0] + a * (x[hi, 0] - x[lo, 0]),
            x[lo, 1] + a * (x[hi, 1] - x[lo, 1]),
            wrap_angle(x[lo, 2] + a * dth),
        ]
    )
    out[inside] = res
    return out, inside


@dataclass(frozen=True)
class RelationErrors:
    """Per used relation: ``trans_err_m`` (K,), ``rot_err_rad`` (K,); ``skipped`` relations were outside the span."""

    trans_err_m: FloatArray
    rot_err_rad: FloatArray
    skipped: int
    kind: str

    @property
    def used(self) -> int:
        return int(self.trans_err_m.shape[0])

    def summary(self) -> dict[str, float | int | str]:
        """Flat metrics: ``trans_error_{mean,std}_m``, ``rot_error_{mean,std}_deg``, ``relations_used``,
        ``relations_skipped``, ``relations_kind`` (NaN errors when no relation was used)."""
        t, r = self.trans_err_m, np.degrees(self.rot_err_rad)
        nan = math.nan
        return {
            "trans_error_mean_m": float(np.mean(t)) if t.size else nan,
            "trans_error_std_m": float(np.std(t)) if t.size else nan,
            "rot_error_mean_deg": float(np.mean(r)) if r.size else nan,
            "rot_error_std_deg": float(np.std(r)) if r.size else nan,
            "relations_used": self.used,
            "relations_skipped": self.skipped,
            "relations_kind": self.kind,
        }


def _nearest(t_sorted: FloatArray, q: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
    hi = np.clip(np.searchsorted(t_sorted, q), 0, t_sorted.size - 1)
    lo = np.clip(hi - 1, 0, t_sorted.size - 1)
    pick = np.where(np.abs(t_sorted[lo] - q) <= np.abs(t_sorted[hi] - q), lo, hi)
    return pick.astype(np.int64), np.abs(t_sorted[pick] - q)


def relation_errors(
    stamps_s: ArrayLike,
    est_xyt: ArrayLike,
    relations: Relations,
    match_tolerance_s: float | None = None,
) -> RelationErrors:
    """Relation errors of the stamped trajectory ``est_xyt`` (N, 3) at ``stamps_s`` (N,) against ``relations``.

    Default: the trajectory is interpolated at the relation stamps (:func:`interpolate_se2`);
    relations with an end outside its span are skipped.  With ``match_tolerance_s`` only
    relations whose both ends are within that many seconds of a trajectory stamp are used,
    with the poses at those stamps; the others are skipped.
    """
    t, x = _stamped(stamps_s, est_xyt)
    if t.size == 0:
        return RelationErrors(np.zeros(0), np.zeros(0), len(relations), relations.kind)
    if match_tolerance_s is not None:
        if not match_tolerance_s >= 0.0:
            raise ValueError(f"match_tolerance_s = {match_tolerance_s}: must be >= 0")
        i1, d1 = _nearest(t, relations.t1_s)
        i2, d2 = _nearest(t, relations.t2_s)
        ok = (d1 <= match_tolerance_s) & (d2 <= match_tolerance_s)
        p1, p2 = x[i1[ok]], x[i2[ok]]
    else:
        p1, in1 = interpolate_se2(t, x, relations.t1_s)
        p2, in2 = interpolate_se2(t, x, relations.t2_s)
        ok = in1 & in2
        p1, p2 = p1[ok], p2[ok]
    d_est = se2_relative(p1, p2).reshape(-1, 3)
    err = se2_relative(relations.rel_xyt[ok], d_est).reshape(-1, 3)
    return RelationErrors(
        np.hypot(err[:, 0], err[:, 1]),
        np.abs(wrap_angle(err[:, 2])),
        int((~ok).sum()),
        relations.kind,
    )


def sample_relations(stamps_s: ArrayLike, ref_xyt: ArrayLike, offsets: Sequence[int] = DEFAULT_OFFSETS) -> Relations:
    """Relations (i, i + k) for every row i and every k in ``offsets`` of the reference ``ref_xyt`` (N, 3)
    at ``stamps_s`` (N,), rows in the order given (the scans' order); kind "sampled from the reference"."""
    t = np.asarray(stamps_s, dtype=np.float64)
    r = np.asarray(ref_xyt, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or t.shape != (r.shape[0],):
        raise ValueError(f"sample_relations: need stamps (N,) and poses (N, 3), got {t.shape} and {r.shape}")
    if any(int(k) < 1 for k in offsets):
        raise ValueError(f"sample_relations: offsets {list(offsets)} must be integers >= 1")
    n = r.shape[0]
    i_all: list[NDArray[np.int64]] = []
    j_all: list[NDArray[np.int64]] = []
    for k in sorted({int(k) for k in offsets}):
        i = np.arange(max(n - k, 0), dtype=np.int64)
        i_all.append(i)
        j_all.append(i + k)
    i_c = np.concatenate(i_all) if i_all else np.zeros(0, dtype=np.int64)
    j_c = np.concatenate(j_all) if j_all else np.zeros(0, dtype=np.int64)
    rel = se2_relative(r[i_c], r[j_c]).reshape(-1, 3)
    return Relations(t[i_c], t[j_c], rel, "sampled from the reference")


def near_pairs(ref_xyt: ArrayLike, max_distance_m: float = 1.0) -> NDArray[np.int64]:
    """Row pairs (K, 2) (i, j), i < j, of the reference poses ``ref_xyt`` (N, 3) at most ``max_distance_m`` apart
    in position, ordered by i then j (see "Near pairs" in the module docstring)."""
    r = np.asarray(ref_xyt, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or not np.all(np.isfinite(r)):
        raise ValueError(f"near_pairs: need finite reference poses (N, 3), got shape {r.shape}")
    if not (math.isfinite(max_distance_m) and max_distance_m > 0.0):
        raise ValueError(f"near_pairs: max_distance_m = {max_distance_m}: must be a finite number > 0")
    n = r.shape[0]
    out: list[NDArray[np.int64]] = []
    for i in range(n - 1):
        d = np.hypot(r[i + 1 :, 0] - r[i, 0], r[i + 1 :, 1] - r[i, 1])
        j = np.flatnonzero(d <= max_distance_m) + i + 1
        if j.size:
            out.append(np.column_stack([np.full(j.size, i, dtype=np.int64), j.astype(np.int64)]))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


def sample_near_relations(stamps_s: ArrayLike, ref_xyt: ArrayLike, max_distance_m: float = 1.0) -> Relations:
    """Relations between every pair of rows of the reference ``ref_xyt`` (N, 3) at ``stamps_s`` (N,) whose positions
    are at most ``max_distance_m`` apart (:func:`near_pairs`); kind "sampled near pairs"."""
    t = np.asarray(stamps_s, dtype=np.float64)
    r = np.asarray(ref_xyt, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or t.shape != (r.shape[0],):
        raise ValueError(f"sample_near_relations: need stamps (N,) and poses (N, 3), got {t.shape} and {r.shape}")
    pairs = near_pairs(r, max_distance_m)
    rel = se2_relative(r[pairs[:, 0]], r[pairs[:, 1]]).reshape(-1, 3)
    return Relations(t[pairs[:, 0]], t[pairs[:, 1]], rel, "sampled near pairs")


def near_pair_errors(est_xyt: ArrayLike, ref_xyt: ArrayLike, max_distance_m: float = 1.0) -> dict[str, float]:
    """Relation errors of ``est_xyt`` (N, 3) over the near pairs of ``ref_xyt`` (N, 3, row for row; see
    :func:`near_pairs`) as flat metrics: ``near_trans_error_{mean,std}_m``, ``near_rot_error_mean_deg`` and
    ``near_relations_used`` (NaN means and 0 used when no pair is that close)."""
    pairs = near_pairs(ref_xyt, max_distance_m)
    if pairs.shape[0] == 0:
        nan = math.nan
        return {
            "near_trans_error_mean_m": nan,
            "near_trans_error_std_m": nan,
            "near_rot_error_mean_deg": nan,
            "near_relations_used": 0,
        }
    t_err, r_err = relative_errors(est_xyt, ref_xyt, pairs)
    return {
        "near_trans_error_mean_m": float(np.mean(t_err)),
        "near_trans_error_std_m": float(np.std(t_err)),
        "near_rot_error_mean_deg": float(np.degrees(np.mean(r_err))),
        "near_relations_used": int(t_err.size),
    }
