"""Rao-Blackwellized particle filter SLAM on laser scans: GMapping (Grisetti, Stachniss and Burgard, "Improved
techniques for grid mapping with Rao-Blackwellized particle filters", IEEE Transactions on Robotics 23(1), 2007)
with the changes of Bachrach, He and Roy 2009 (§5.3) for a vehicle without wheel odometry.

Each particle is a trajectory; its map is the scans placed along it.  For each processed scan
(:meth:`Rbpf._step`) every particle is predicted by the motion (wheel odometry, or laser odometry: the scan
matched against the previous one), its scan matched against its recent scans and, to close loops, against its
old scans near the best particle; the new pose is drawn from the Gaussian product of match and prediction
(the improved proposal, Grisetti 2007 §III), the weight grows by the match's likelihood counted as
``weight_effective_points`` independent points, and the particles are resampled when N_eff drops
(Grisetti 2007 §IV).

Deviations from GMapping: a particle's map for matching is its scans, not a grid (resampling copies poses,
not grids; :meth:`Rbpf.best_map` builds the best particle's grid on demand), and the match has a second,
loop-closing stage, because proposals as narrow as a scan matcher's do not spread enough to cover the drift
around a loop.  The reasons for each choice, with the measurements: docs/slam.md.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hoverfly.mapping.grid import GridConfig, OccupancyGrid
from hoverfly.messages import LaserScan, MatchFailure, ScanReference
from hoverfly.runtime.columns import Column, ReferenceStore, ScanStore, checked_index
from hoverfly.scan_matching.batch import Query, cropped_table, match_query
from hoverfly.scan_matching.config import MatchConfig
from hoverfly.scan_matching.likelihood import LikelihoodTable, chain_starts, table_from_points
from hoverfly.scan_matching.matcher import MatchResult, match_table, wide_window_config
from hoverfly.scan_matching.points import scan_points, thin_points
from hoverfly.transform import se2_compose, se2_relative, se2_transform_points, wrap_angle
from hoverfly.validation import ConfigError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
_T = TypeVar("_T")
_R = TypeVar("_R")

__all__ = [
    "Rbpf",
    "RbpfConfig",
    "RbpfCounters",
    "default_laser_odometry_matcher",
    "default_proposal_matcher",
    "default_threads",
    "systematic_resample",
]


def default_threads() -> int:
    """Threads of the particle loop by default: min(2, the machine's CPU count)."""
    return min(2, os.cpu_count() or 1)


def default_proposal_matcher() -> MatchConfig:
    """The matcher of the proposal: 5 cm table and steps (the grid's cells), sigma 5 cm, 0.5° steps, 20 effective
    points, beams to 30 m (in a long corridor the along-track position and the heading are in the far beams)."""
    return dataclasses.replace(
        wide_window_config(),
        table_resolution_m=0.05,
        step_xy_m=0.05,
        cov_half_steps=3,
        step_theta_rad=math.radians(0.5),
        sigma_m=0.05,
        window_xy_m=0.25,
        window_theta_rad=math.radians(5.0),
        multires_levels=3,
        point_min_spacing_m=0.1,
        min_score_per_point=0.15,
        range_max_m=30.0,
        max_std_xy_m=0.3,
        max_std_theta_rad=math.radians(5.0),
    )


def default_laser_odometry_matcher() -> MatchConfig:
    """The laser odometry without wheel odometry: :func:`~hoverfly.scan_matching.matcher.wide_window_config`
    (+-1.6 m, +-80°) accepting a score per point down to 0.2 (clutter at a turn scores low at the right pose)."""
    return dataclasses.replace(wide_window_config(), min_score_per_point=0.2)


def _positive(name: str, v: float, lo: float = 0.0, hi: float = math.inf, closed: bool = False) -> None:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v >= lo if closed else v > lo) and v <= hi
    if not ok:
        rng = f"[{lo}, {hi}]" if closed else f"({lo}, {hi}]"
        raise ConfigError(f"RbpfConfig.{name} = {v!r}: must be a finite number in {rng}")


@dataclass(frozen=True)
class RbpfConfig:
    """The particle filter; docs/slam.md says what each group of fields does.

    Odometry noise model (odometry given without a covariance; GMapping's srr/srt/str/stt):
    sigma_xy = ``odom_trans_per_m`` |d_xy| + ``odom_trans_per_rad`` |d_theta|, sigma_theta =
    ``odom_rot_per_rad`` |d_theta| + ``odom_rot_per_m`` |d_xy|, plus the floors ``motion_floor_*``.
    The proposal's window is ``proposal_window_sigmas`` standard deviations of the predicted motion
    (clipped to ``window_*_min``..``window_*_max``); a closed loop's jump is weighed against a drift of
    the loop window over ``loop_window_sigmas``; the references are cropped to the query's box grown by
    the window, the saturation distance and ``local_box_margin_m`` / ``loop_box_margin_m``.
    """

    particles: int = 30
    linear_update_m: float = 0.5
    angular_update_rad: float = 0.25
    resample_threshold: float = 0.5
    motion_cov_scale: float = 1.0
    motion_floor_xy_m: float = 0.02
    motion_floor_theta_rad: float = math.radians(1.0)
    odom_trans_per_m: float = 0.15
    odom_trans_per_rad: float = 0.05
    odom_rot_per_rad: float = 0.2
    odom_rot_per_m: float = 0.1
    window_xy_min_m: float = 0.12
    window_xy_max_m: float = 0.6
    window_theta_min_rad: float = math.radians(3.0)
    window_theta_max_rad: float = math.radians(15.0)
    proposal_window_sigmas: float = 3.0
    local_box_margin_m: float = 0.3
    weight_effective_points: float = 3.0
    ref_recent_scans: int = 5
    ref_max_old_scans: int = 20
    ref_radius_m: float = 8.0
    loop_gap_scans: int = 15
    loop_min_old_scans: int = 3
    loop_window_xy_m: float = 1.0
    loop_window_theta_rad: float = math.radians(10.0)
    loop_window_sigmas: float = 3.0
    loop_box_margin_m: float = 0.5
    loop_accept_ratio: float = 0.9
    loop_min_inlier_fraction: float = 0.5
    loop_motion_penalty: bool = True
    local_map_old_scans: bool = False
    accept_degenerate_matches: bool = True
    deskew: bool = True
    proposal_sample_scale: float = 1.0
    motion_prior: bool = True
    lo_alt_score_ratio: float = 1.15
    far_range_m: float = 30.0
    query_range_margin_m: float = 0.0
    far_below_points: int = 40
    motion_prior_scans: int = 5
    motion_prior_std_xy_m: float = 0.5
    motion_prior_std_theta_rad: float = math.radians(30.0)
    ref_point_spacing_m: float = 0.05
    seed: int = 0
    threads: int = field(default_factory=default_threads)
    proposal: MatchConfig = field(default_factory=default_proposal_matcher)
    laser_odometry: MatchConfig = field(default_factory=default_laser_odometry_matcher)

    def __post_init__(self) -> None:
        if not isinstance(self.particles, int) or isinstance(self.particles, bool) or not 1 <= self.particles <= 10000:
            raise ConfigError(f"RbpfConfig.particles = {self.particles!r}: must be an integer in [1, 10000]")
        if not isinstance(self.threads, int) or isinstance(self.threads, bool) or not 1 <= self.threads <= 64:
            raise ConfigError(f"RbpfConfig.threads = {self.threads!r}: must be an integer in [1, 64]")
        _positive("linear_update_m", self.linear_update_m, 0.0, 100.0, closed=True)
        _positive("angular_update_rad", self.angular_update_rad, 0.0, 2 * math.pi, closed=True)
        _positive("resample_threshold", self.resample_threshold, 0.0, 1.0, closed=True)
        _positive("motion_cov_scale", self.motion_cov_scale, 0.0, 1e6)
        for name in (
            "motion_floor_xy_m",
            "motion_floor_theta_rad",
            "odom_trans_per_m",
            "odom_trans_per_rad",
            "odom_rot_per_rad",
            "odom_rot_per_m",
        ):
            _positive(name, getattr(self, name), 0.0, 100.0, closed=True)
        _positive("window_xy_min_m", self.window_xy_min_m, 0.0, 20.0)
        _positive("window_xy_max_m", self.window_xy_max_m, self.window_xy_min_m, 20.0, closed=True)
        _positive("window_theta_min_rad", self.window_theta_min_rad, 0.0, math.pi)
        _positive("window_theta_max_rad", self.window_theta_max_rad, self.window_theta_min_rad, math.pi, closed=True)
        _positive("weight_effective_points", self.weight_effective_points, 0.0, 1e6)
        _positive("proposal_window_sigmas", self.proposal_window_sigmas, 0.0, 100.0)
        _positive("loop_window_sigmas", self.loop_window_sigmas, 0.0, 100.0)
        _positive("local_box_margin_m", self.local_box_margin_m, 0.0, 100.0, closed=True)
        _positive("loop_box_margin_m", self.loop_box_margin_m, 0.0, 100.0, closed=True)
        _positive("loop_window_xy_m", self.loop_window_xy_m, 0.0, 20.0)
        _positive("loop_window_theta_rad", self.loop_window_theta_rad, 0.0, math.pi)
        _positive("loop_accept_ratio", self.loop_accept_ratio, 0.0, 10.0, closed=True)
        _positive("loop_min_inlier_fraction", self.loop_min_inlier_fraction, 0.0, 1.0, closed=True)
        _positive("far_range_m", self.far_range_m, 0.0, 1000.0)
        _positive(
            "query_range_margin_m", self.query_range_margin_m, 0.0, min(self.proposal.range_max_m, 100.0), closed=True
        )
        if self.query_range_margin_m >= self.laser_odometry.range_max_m:
            raise ConfigError(
                f"RbpfConfig.query_range_margin_m = {self.query_range_margin_m}: must be below "
                f"laser_odometry.range_max_m = {self.laser_odometry.range_max_m}"
            )
        for name in (
            "ref_recent_scans",
            "ref_max_old_scans",
            "loop_gap_scans",
            "loop_min_old_scans",
            "far_below_points",
            "motion_prior_scans",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 1000:
                raise ConfigError(f"RbpfConfig.{name} = {v!r}: must be an integer in [0, 1000]")
        if self.motion_prior_scans < 1:
            raise ConfigError(f"RbpfConfig.motion_prior_scans = {self.motion_prior_scans}: must be >= 1")
        if self.ref_recent_scans < 1:
            raise ConfigError(f"RbpfConfig.ref_recent_scans = {self.ref_recent_scans}: must be >= 1")
        _positive("ref_radius_m", self.ref_radius_m, 0.0, 1000.0)
        _positive("lo_alt_score_ratio", self.lo_alt_score_ratio, 0.0, 100.0)
        _positive("proposal_sample_scale", self.proposal_sample_scale, 0.0, 10.0, closed=True)
        _positive("motion_prior_std_xy_m", self.motion_prior_std_xy_m, 0.0, 100.0)
        _positive("motion_prior_std_theta_rad", self.motion_prior_std_theta_rad, 0.0, 2 * math.pi)
        _positive("ref_point_spacing_m", self.ref_point_spacing_m, 0.0, 1.0, closed=True)


def systematic_resample(weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Low-variance (systematic) resampling: N indices drawn for normalised ``weights`` (N,).

    One uniform offset u in [0, 1/N); index i is drawn once for every point u + k/N that
    falls in its slice of the cumulative weights, so particle i is drawn floor(N w_i) or
    ceil(N w_i) times.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w < 0.0) or not w.sum() > 0.0:
        raise ValueError("systematic_resample: weights must be a non-empty 1-D array of finite numbers >= 0, sum > 0")
    n = w.size
    c = np.cumsum(w / w.sum())
    c[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.searchsorted(c, u, side="right").astype(np.int64)


_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def _after_fork_in_child() -> None:
    # A forked child has none of the parent's pool threads, and the lock may have been held at the fork.
    global _POOLS_LOCK
    _POOLS_LOCK = threading.Lock()
    _POOLS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _pool(threads: int) -> ThreadPoolExecutor:
    """A thread pool of ``threads`` workers shared by the filters of this process (made anew after a fork)."""
    key = (os.getpid(), threads)
    with _POOLS_LOCK:
        ex = _POOLS.get(key)
        if ex is None:
            ex = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="rbpf")
            _POOLS[key] = ex
    return ex


def _parallel_map(threads: int, fn: Callable[[_T], _R], items: Sequence[_T]) -> list[_R]:
    """``[fn(x) for x in items]`` on ``threads`` threads when more than one: the items dealt out in turn
    (x0 to the calling thread, x1 to a pool thread, ...), each thread running its share in order; the
    results in item order."""
    items = list(items)
    k = min(threads, len(items))
    if k <= 1:
        return [fn(x) for x in items]

    def share(j: int) -> list[_R]:
        return [fn(x) for x in items[j::k]]

    pending = [_pool(threads).submit(share, j) for j in range(1, k)]
    shares = [share(0)] + [f.result() for f in pending]
    out: list[_R] = [None] * len(items)  # type: ignore[list-item]
    for j, part in enumerate(shares):
        out[j::k] = part
    return out


def _first_of_each(keys: Sequence[Hashable]) -> list[int]:
    """For each position, the first position holding an equal key (positions of ``keys``)."""
    first: dict[Hashable, int] = {}
    return [first.setdefault(key, i) for i, key in enumerate(keys)]


@dataclass
class RbpfCounters:
    """What a filter has done so far: scans given and processed, particle matches (local, loop, accepted
    loops, failed: the proposal fell back to the motion model, with the failure kinds counted), laser-odometry
    steps without a usable match, and resamplings."""

    scans_seen: int = 0
    matches: int = 0
    loop_matches: int = 0
    loop_accepted: int = 0
    failed_matches: int = 0
    failure_reasons: dict[str, int] = field(default_factory=dict)
    lo_failures: int = 0
    resamples: int = 0


@dataclass(frozen=True)
class _Prediction:
    """Per particle: the predicted pose (3,), its covariance (3, 3) and the proposal's matcher (its window)."""

    poses: tuple[FloatArray, ...]
    covs: tuple[FloatArray, ...]
    window_cfgs: tuple[MatchConfig, ...]


@dataclass(frozen=True)
class _LocalMatches:
    """Per particle: its local match (None: no table or too few points) and the first particle sharing its
    recent history (hence its table and match); how many particles were matched."""

    results: tuple[MatchResult | None, ...]
    groups: tuple[int, ...]
    n_matched: int


@dataclass(frozen=True)
class _LoopTables:
    """Per particle: the key of its old scans' history and their table (None: no loop search)."""

    keys: tuple[bytes | None, ...]
    tables: tuple[LikelihoodTable | None, ...]


@dataclass(frozen=True)
class _LoopMatches:
    """Per particle: its loop match (None: none searched); how many particles were matched."""

    results: tuple[MatchResult | None, ...]
    n_matched: int


@dataclass(frozen=True)
class _Proposal:
    """The new poses (N, 3), the log-weight increments (N,), the loops accepted and the kinds of the failed
    matches (one per particle that fell back to the motion model)."""

    poses: FloatArray
    dlogw: FloatArray
    loop_accepted: int
    failures: tuple[str, ...]


@dataclass
class _ScanData:
    stamp_s: float
    points: FloatArray  # (M, 2) thinned, sensor frame, for the reference
    starts: NDArray[np.bool_]  # (M,) contour chain starts
    query: FloatArray  # (Q, 2) sensor frame, for matching
    scan: LaserScan
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    twist_xyt_per_s: FloatArray | None = None  # the motion it was de-skewed with (None: not)


class _ScanList:
    """The processed scans, as :class:`_ScanData` by index, their arrays in spilling columns
    (:mod:`hoverfly.runtime.columns`): on a long flight the filter's memory holds the columns' last chunks and
    the ``cache`` most recently read scans, not every scan (about 26 kB each as arrays).  Values come back
    exactly as stored."""

    def __init__(self, cache: int = 256) -> None:
        self._refs = ReferenceStore()
        self._scans = ScanStore()
        self._twists = Column((4,))  # (given, vx, vy, omega)
        self._cache: OrderedDict[int, _ScanData] = OrderedDict()
        self._cache_n = cache

    def append(self, sd: _ScanData) -> None:
        self._refs.append(ScanReference(sd.points, sd.starts, sd.query))
        self._scans.append((sd.scan, sd.roll_rad, sd.pitch_rad))
        t = sd.twist_xyt_per_s
        self._twists.append((0.0, 0.0, 0.0, 0.0) if t is None else (1.0, float(t[0]), float(t[1]), float(t[2])))
        self._remember(len(self) - 1, sd)

    def _remember(self, i: int, sd: _ScanData) -> None:
        self._cache[i] = sd
        self._cache.move_to_end(i)
        while len(self._cache) > self._cache_n:
            self._cache.popitem(last=False)

    def __len__(self) -> int:
        return len(self._scans)

    def __getitem__(self, i: int) -> _ScanData:
        i = checked_index(i, len(self), "processed scan")
        sd = self._cache.get(i)
        if sd is None:
            ref = self._refs[i]
            scan, roll, pitch = self._scans[i]
            g, vx, vy, w = self._twists[i].tolist()
            twist = np.array([vx, vy, w]) if g else None
            sd = _ScanData(scan.stamp_s, ref.points, ref.starts, ref.query, scan, roll, pitch, twist)
        self._remember(i, sd)
        return sd

    def __iter__(self) -> Iterator[_ScanData]:
        for i in range(len(self)):
            yield self[i]

    @property
    def nbytes(self) -> int:
        return self._refs.nbytes + self._scans.nbytes


def _is_pd(cov: FloatArray) -> bool:
    """Whether ``cov`` (3, 3) is finite, symmetric and positive definite."""
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=1e-5, atol=1e-9):
        return False
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return False
    return True


def _fuse(a: FloatArray, cov_a: FloatArray, b: FloatArray, cov_b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Product of the Gaussians N(a, cov_a) and N(b, cov_b) over (x, y, theta) (theta difference wrapped)."""
    diff = b - a
    diff[2] = float(wrap_angle(diff[2]))
    gain = cov_a @ np.linalg.inv(cov_a + cov_b)
    mean = a + gain @ diff
    mean[2] = float(wrap_angle(mean[2]))
    cov = cov_a - gain @ cov_a
    return mean, 0.5 * (cov + cov.T)


def _rot_cov(cov: FloatArray, theta: float) -> FloatArray:
    c, s = math.cos(theta), math.sin(theta)
    j = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(j @ cov @ j.T)


class Rbpf:
    """GMapping-style SLAM: feed scans in time order to :meth:`process`."""

    def __init__(self, cfg: RbpfConfig | None = None, initial_pose_xyt: ArrayLike | None = None) -> None:
        self.cfg = cfg or RbpfConfig()
        self._rng = np.random.default_rng(self.cfg.seed)
        n = self.cfg.particles
        p0 = np.zeros(3) if initial_pose_xyt is None else np.asarray(initial_pose_xyt, dtype=np.float64)
        if p0.shape != (3,) or not np.all(np.isfinite(p0)):
            raise ValueError(f"Rbpf: initial_pose_xyt must be 3 finite numbers, got {initial_pose_xyt!r}")
        self._p0 = p0
        self._cap = 256
        self._poses = np.zeros((n, self._cap, 3))  # per particle, pose of each processed scan
        self._k = 0  # processed scans
        self._logw = np.zeros(n)
        self._acc = np.zeros(n)  # accumulated log weight, kept through resampling: picks the best particle
        self._scans = _ScanList()
        self._pending = np.zeros(3)  # motion since the last processed scan, its frame
        self._pending_cov = np.zeros((3, 3))
        self._lo_table: LikelihoodTable | Future[LikelihoodTable] | None = None
        self._motions: list[FloatArray] = []  # the last laser-odometry motions: the constant-velocity prior
        self._motion_ok = True
        self._last_stamp_s = math.nan  # the stamp of the last scan given to process: the twist for de-skewing
        self.counters = RbpfCounters()
        # Per particle, its last ref_recent_scans scans' reference points in the world (M_j, 2), oldest first.
        self._recent_world: list[list[FloatArray]] = [[] for _ in range(n)]
        self._wcfg: dict[tuple[float, float], MatchConfig] = {}
        self._lcfg = dataclasses.replace(
            self.cfg.proposal, window_xy_m=self.cfg.loop_window_xy_m, window_theta_rad=self.cfg.loop_window_theta_rad
        )

    # ------------------------------------------------------------------ state

    def __getstate__(self) -> dict[str, object]:
        # Picklable (e.g. to a worker process): the laser-odometry table being built on a thread is waited for.
        state = dict(self.__dict__)
        if isinstance(self._lo_table, Future):
            state["_lo_table"] = self._lo_table.result()
        return state

    @property
    def n_processed(self) -> int:
        return self._k

    @property
    def scans_seen(self) -> int:
        return self.counters.scans_seen

    @property
    def matches(self) -> int:
        return self.counters.matches

    @property
    def loop_matches(self) -> int:
        return self.counters.loop_matches

    @property
    def failed_matches(self) -> int:
        return self.counters.failed_matches

    @property
    def failure_reasons(self) -> dict[str, int]:
        return self.counters.failure_reasons

    @property
    def lo_failures(self) -> int:
        return self.counters.lo_failures

    @property
    def resamples(self) -> int:
        return self.counters.resamples

    @property
    def weights(self) -> FloatArray:
        """Normalised particle weights (N,)."""
        w = np.exp(self._logw - self._logw.max())
        return np.asarray(w / w.sum())

    @property
    def neff(self) -> float:
        """Effective sample size 1 / sum(w^2) of the normalised weights (1..N)."""
        w = self.weights
        return float(1.0 / np.sum(w * w))

    def _best(self) -> int:
        return int(np.argmax(self._acc))

    def best_pose(self) -> FloatArray:
        """Pose (3,) of the best particle at the last processed scan (the initial pose before any)."""
        if self._k == 0:
            return self._p0.copy()
        return np.asarray(self._poses[self._best(), self._k - 1].copy())

    def best_trajectory(self) -> tuple[FloatArray, FloatArray]:
        """(stamps (K,) s, poses (K, 3)) of the best particle at the K processed scans."""
        stamps = np.array([s.stamp_s for s in self._scans], dtype=np.float64)
        return stamps, np.asarray(self._poses[self._best(), : self._k].copy())

    def reference_scans(self) -> list[ScanReference]:
        """The processed scans in their sensor frame (reference points, chain starts, query points), in order:
        what :func:`hoverfly.mapping.posegraph.refine_trajectory` matches along :meth:`best_trajectory`."""
        return [ScanReference(s.points, s.starts, s.query) for s in self._scans]

    def reference_scan(self, k: int) -> ScanReference:
        """Processed scan ``k`` (negative: from the end) in its sensor frame, as :meth:`reference_scans` gives it."""
        s = self._scans[k]
        return ScanReference(s.points, s.starts, s.query)

    def keyframes(self) -> tuple[tuple[LaserScan, ...], FloatArray]:
        """The processed scans as given to :meth:`process` (or :meth:`start_from`), in order, and the roll and
        pitch (K, 2) rad they were levelled with: the scans a saved state keeps at its nodes."""
        rp = np.array([(s.roll_rad, s.pitch_rad) for s in self._scans], dtype=np.float64).reshape(-1, 2)
        return tuple(s.scan for s in self._scans), rp

    def keyframe_twists(self) -> FloatArray:
        """The twist (K, 3) (vx m/s, vy m/s, omega rad/s, sensor frame) each processed scan was de-skewed with,
        zeros for one that was not (``deskew``, a scan without beam times, the first)."""
        z = np.zeros(3)
        return np.array([z if s.twist_xyt_per_s is None else s.twist_xyt_per_s for s in self._scans]).reshape(-1, 3)

    def particle_poses(self) -> FloatArray:
        """Poses (N, 3) of every particle at the last processed scan."""
        if self._k == 0:
            return np.tile(self._p0, (self.cfg.particles, 1))
        return np.asarray(self._poses[:, self._k - 1].copy())

    def memory_bytes(self) -> int:
        """Bytes held by the trajectories, the stored scans and the particles' recent scans placed in the
        world (the filter's state; arrays shared by copies of a particle counted once)."""
        b = int(self._poses.nbytes) + self._scans.nbytes
        placed = {id(w): w.nbytes for ring in self._recent_world for w in ring}
        return b + sum(placed.values())

    def best_map(self, grid_cfg: GridConfig | None = None) -> OccupancyGrid:
        """The best particle's occupancy grid (capped log-odds, ``grid_cfg`` or the defaults),
        built from the scans along its trajectory."""
        return self.map_along(self.best_trajectory()[1], grid_cfg)

    def map_along(self, poses_xyt: ArrayLike, grid_cfg: GridConfig | None = None) -> OccupancyGrid:
        """The occupancy grid of the processed scans placed at ``poses_xyt`` (K, 3), one per scan from the first
        (K at most the scans processed; e.g. a trajectory refined by :mod:`hoverfly.mapping.posegraph`)."""
        poses = np.asarray(poses_xyt, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] > len(self._scans):
            raise ValueError(f"Rbpf.map_along: poses must be (K, 3), K <= {len(self._scans)}, got {poses.shape}")
        gcfg = grid_cfg or GridConfig()
        grid = OccupancyGrid(gcfg, (float(self._p0[0]), float(self._p0[1])))
        for sd, pose in zip(self._scans, poses, strict=False):
            sc = sd.scan
            if sd.roll_rad or sd.pitch_rad:
                grid.insert_laser_scan(pose, sc, sd.roll_rad, sd.pitch_rad)
            else:
                grid.insert_ranges(pose, sc.ranges_m, sc.angles_rad(), sc.range_max_m * 0.99)
        return grid

    def start_from(
        self,
        scans: Sequence[LaserScan],
        poses_xyt: ArrayLike,
        roll_pitch_rad: ArrayLike | None = None,
        twists_xyt_per_s: ArrayLike | None = None,
    ) -> None:
        """Start from a saved map instead of an empty one: every particle's trajectory begins with ``scans`` (K)
        placed at ``poses_xyt`` (K, 3) (e.g. a saved pose graph's nodes, :mod:`hoverfly.mapping.state`),
        levelled by ``roll_pitch_rad`` (K, 2) and de-skewed by ``twists_xyt_per_s`` (K, 3) (zeros: not).  The
        next scan given to :meth:`process` continues from the last of them: its laser odometry matches it
        against that scan, its particles against their recent and old scans as usual, so the map grows from the
        saved one.  Only before the first :meth:`process`."""
        if self._k or self.counters.scans_seen:
            raise ValueError("Rbpf.start_from: the filter has already processed scans")
        poses = np.asarray(poses_xyt, dtype=np.float64)
        k = len(scans)
        if k < 1 or poses.shape != (k, 3) or not np.all(np.isfinite(poses)):
            raise ValueError(f"Rbpf.start_from: poses must be finite ({k}, 3) for {k} >= 1 scans, got {poses.shape}")
        rp = np.zeros((k, 2)) if roll_pitch_rad is None else np.asarray(roll_pitch_rad, dtype=np.float64)
        if rp.shape != (k, 2) or not np.all(np.isfinite(rp)):
            raise ValueError(f"Rbpf.start_from: roll_pitch_rad must be finite ({k}, 2), got {rp.shape}")
        tw = np.zeros((k, 3)) if twists_xyt_per_s is None else np.asarray(twists_xyt_per_s, dtype=np.float64)
        if tw.shape != (k, 3) or not np.all(np.isfinite(tw)):
            raise ValueError(f"Rbpf.start_from: twists_xyt_per_s must be finite ({k}, 3), got {tw.shape}")
        self._scans = _ScanList()
        for sc, (r, p), t in zip(scans, rp, tw, strict=True):
            self._scans.append(self._scan_data(sc, float(r), float(p), t if np.any(t != 0.0) else None))
        while self._cap < k:
            self._cap *= 2
        self._poses = np.zeros((self.cfg.particles, self._cap, 3))
        self._poses[:, :k] = poses
        self._k = k
        self._p0 = poses[0].copy()
        recent = [self._world(self._scans[j], poses[j]) for j in range(max(0, k - self.cfg.ref_recent_scans), k)]
        self._recent_world = [list(recent) for _ in range(self.cfg.particles)]
        # The constant-velocity prior from the last saved steps; the laser odometry's reference is the last scan.
        steps = np.asarray(se2_relative(poses[:-1], poses[1:])).reshape(-1, 3)
        self._motions = [d.copy() for d in steps[-self.cfg.motion_prior_scans :]]
        lc = self.cfg.laser_odometry
        pts = scan_points(scans[-1], lc.range_max_m)
        if pts.shape[0] >= lc.min_points:
            self._lo_table = table_from_points(pts, chain_starts(pts, lc.contour_gap_m, lc.contour_gap_ratio), lc)

    # ------------------------------------------------------------------ filter

    def _grow(self) -> None:
        if self._k < self._cap:
            return
        self._cap *= 2
        p = np.zeros((self.cfg.particles, self._cap, 3))
        p[:, : self._k] = self._poses[:, : self._k]
        self._poses = p

    def _scan_data(
        self, scan: LaserScan, roll_rad: float = 0.0, pitch_rad: float = 0.0, twist_xyt_per_s: FloatArray | None = None
    ) -> _ScanData:
        pc = self.cfg.proposal
        range_m = pc.range_max_m
        margin = self.cfg.query_range_margin_m

        def points(r: float) -> FloatArray:
            return scan_points(scan, r, roll_rad=roll_rad, pitch_rad=pitch_rad, twist_xyt_per_s=twist_xyt_per_s)

        query = thin_points(points(min(range_m, scan.range_max_m) - margin), pc.point_min_spacing_m)
        if query.shape[0] < self.cfg.far_below_points and self.cfg.far_range_m > range_m:
            # Outdoors or in a hall little lies within the proposal's range: use the far beams too.
            range_m = self.cfg.far_range_m
            query = thin_points(points(min(range_m, scan.range_max_m) - margin), pc.point_min_spacing_m)
        pts = points(range_m)
        starts = chain_starts(pts, pc.contour_gap_m, pc.contour_gap_ratio)
        if self.cfg.ref_point_spacing_m > 0.0 and pts.shape[0]:
            # Thin but keep chain breaks: a point starts a chain if it did or its kept predecessor is not adjacent.
            keep = np.zeros(pts.shape[0], dtype=bool)
            last = -1
            sp2 = self.cfg.ref_point_spacing_m**2
            for i in range(pts.shape[0]):
                if starts[i] or last < 0 or float(np.sum((pts[i] - pts[last]) ** 2)) >= sp2:
                    keep[i] = True
                    last = i
            idx = np.flatnonzero(keep)
            new_starts = starts[idx].copy()
            pts = pts[idx]
            starts = new_starts
        return _ScanData(scan.stamp_s, pts, starts, query, scan, roll_rad, pitch_rad, twist_xyt_per_s)

    def _motion_cov_from_odometry(self, d: FloatArray) -> FloatArray:
        c = self.cfg
        dxy = math.hypot(d[0], d[1])
        dth = abs(float(wrap_angle(d[2])))
        s_xy = c.odom_trans_per_m * dxy + c.odom_trans_per_rad * dth
        s_t = c.odom_rot_per_rad * dth + c.odom_rot_per_m * dxy
        return np.diag([s_xy**2, s_xy**2, s_t**2])

    def _lo_match(self, table: LikelihoodTable, pts: FloatArray, center: FloatArray) -> MatchResult | None:
        """Laser-odometry match of ``pts`` (sensor frame) around ``center``: the result if usable (ok, or, with
        ``accept_degenerate_matches``, a degenerate but positive definite covariance away from the window's
        edge), else None."""
        c = self.cfg
        r = match_table(table, pts, center, c.laser_odometry)
        if r.ok:
            return r
        if (
            c.accept_degenerate_matches
            and r.failure is MatchFailure.DEGENERATE
            and _is_pd(r.covariance)
            and not self._at_edge(r, center)
        ):
            return r
        return None

    def _remember(self, d: FloatArray) -> None:
        self._motions.append(d.copy())
        del self._motions[: -self.cfg.motion_prior_scans]

    def _at_edge(self, r: MatchResult, center: FloatArray) -> bool:
        """Whether the match ``r`` lies within two steps of its search window's boundary around ``center`` (3,):
        the best pose may be beyond the window."""
        lc = self.cfg.laser_odometry
        off = r.pose_xyt - center
        lim_xy = lc.window_xy_m - 2.0 * lc.step_xy_m
        return bool(
            max(abs(off[0]), abs(off[1])) >= lim_xy
            or abs(float(wrap_angle(off[2]))) >= lc.window_theta_rad - 2.0 * lc.step_theta_rad
        )

    def _laser_motion(self, scan: LaserScan) -> tuple[FloatArray, FloatArray, bool]:
        """The motion (3,) from the previous scan to ``scan``, its covariance (3, 3) in the previous scan's frame,
        and whether a match measured it (docs/slam.md, "Laser odometry without wheel odometry")."""
        c = self.cfg
        lc = c.laser_odometry
        pts = scan_points(scan, lc.range_max_m)
        query = scan_points(scan, min(lc.range_max_m, scan.range_max_m) - c.query_range_margin_m)
        # Constant velocity: the median of the last few motions, so that one bad match does not become the next prior.
        d_cv = np.median(np.array(self._motions), axis=0) if self._motions else np.zeros(3)
        cov_cv = np.diag([c.motion_prior_std_xy_m**2, c.motion_prior_std_xy_m**2, c.motion_prior_std_theta_rad**2])
        prev_table = self._lo_table.result() if isinstance(self._lo_table, Future) else self._lo_table
        if pts.shape[0] >= lc.min_points:
            # This scan's table is first needed by the next scan: with threads, built while the particles match.
            st = chain_starts(pts, lc.contour_gap_m, lc.contour_gap_ratio)
            if c.threads > 1:
                self._lo_table = _pool(c.threads).submit(table_from_points, pts, st, lc)
            else:
                self._lo_table = table_from_points(pts, st, lc)
        if prev_table is None:
            return np.zeros(3), np.zeros((3, 3)), True
        best: MatchResult | None = None
        if query.shape[0] >= lc.min_points:
            best = self._lo_match(prev_table, query, np.zeros(3))
            far = math.hypot(d_cv[0], d_cv[1]) > 0.5 * lc.window_xy_m or abs(d_cv[2]) > 0.5 * lc.window_theta_rad
            if c.motion_prior and (best is None or not best.ok or far):
                # The window is centred on no motion; a scan beyond it (or a weak match) may be found around the
                # constant-velocity prediction.
                alt = self._lo_match(prev_table, query, d_cv)
                if alt is not None and (
                    best is None
                    or (self._at_edge(best, np.zeros(3)) and not self._at_edge(alt, d_cv))
                    or alt.score_per_point > c.lo_alt_score_ratio * best.score_per_point
                    or (not best.ok and c.lo_alt_score_ratio * alt.score_per_point >= best.score_per_point)
                ):
                    best = alt
        if best is None:
            self.counters.lo_failures += 1
            self._remember(d_cv)
            return d_cv.copy(), cov_cv, False
        d = best.pose_xyt.copy()
        cov = np.asarray(best.covariance, dtype=np.float64)
        if c.motion_prior:
            d, cov = _fuse(d, cov, d_cv, cov_cv)
        self._remember(d)
        return d, cov, True

    def laser_motion(self, scan: LaserScan) -> tuple[FloatArray, FloatArray, bool]:
        """The laser odometry that :meth:`process` uses without wheel odometry, alone: the motion (3,) from the
        previous scan given here to ``scan``, its covariance (3, 3) in the previous scan's frame, and whether a
        match measured it (else it is the constant-velocity prior).  For a filter used as laser odometry only
        (localization on a fixed map); not to be mixed with :meth:`process` on the same filter."""
        return self._laser_motion(scan)

    def process(
        self,
        scan: LaserScan,
        odometry_delta_xyt: ArrayLike | None = None,
        odometry_cov: ArrayLike | None = None,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> bool:
        """Feed one scan; returns True if it was processed (enough motion since the last, or the first).

        ``odometry_delta_xyt`` (3,): the wheel-odometry motion since the previous scan given to
        this method, in the previous scan's frame (dx m, dy m, dtheta rad); ``odometry_cov``
        (3, 3) its covariance (default: the config's odometry noise model).  Without odometry
        the motion comes from matching this scan against the previous one (laser odometry).
        ``roll_rad`` / ``pitch_rad``: the sensor's tilt, to level the points of a tilted scan plane (a
        flying vehicle's; :func:`~hoverfly.scan_matching.points.scan_points`) before they are matched
        and stored.
        """
        if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            raise ValueError(f"Rbpf.process: roll_rad {roll_rad!r} and pitch_rad {pitch_rad!r} must be finite")
        self.counters.scans_seen += 1
        if odometry_delta_xyt is not None:
            d = np.asarray(odometry_delta_xyt, dtype=np.float64)
            if d.shape != (3,) or not np.all(np.isfinite(d)):
                raise ValueError(
                    f"Rbpf.process: odometry_delta_xyt must be 3 finite numbers, got {odometry_delta_xyt!r}"
                )
            if odometry_cov is None:
                cov = self._motion_cov_from_odometry(d)
            else:
                cov = np.asarray(odometry_cov, dtype=np.float64)
                if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
                    raise ValueError(f"Rbpf.process: odometry_cov must be a finite (3, 3) array, got {cov.shape}")
        elif odometry_cov is not None:
            raise ValueError("Rbpf.process: odometry_cov given without odometry_delta_xyt")
        else:
            d, cov, ok = self._laser_motion(scan)
            self._motion_ok = self._motion_ok and ok
        # The sweep's motion: this scan's step from the previous one over their stamps (a scan whose beams are
        # time_increment_s apart is de-skewed with it when processed; a log without beam times is not).
        dt = scan.stamp_s - self._last_stamp_s
        twist = d / dt if self.cfg.deskew and scan.time_increment_s > 0.0 and 0.0 < dt < 1.0 else None
        self._last_stamp_s = scan.stamp_s
        # Accumulate the motion (and, to first order, its covariance) since the last processed scan.
        prev = self._pending
        rc = _rot_cov(cov, float(prev[2]))
        self._pending = se2_compose(prev, d)
        self._pending_cov = self._pending_cov + rc
        if self._k > 0:
            moved = self._pending
            if (
                math.hypot(moved[0], moved[1]) < self.cfg.linear_update_m
                and abs(float(wrap_angle(moved[2]))) < self.cfg.angular_update_rad
            ):
                return False
        sd = self._scan_data(scan, roll_rad, pitch_rad, twist)
        self._grow()
        if self._k == 0:
            self._poses[:, 0] = self._p0
            w0 = self._world(sd, self._poses[0, 0])
            self._recent_world = [[w0] for _ in range(self.cfg.particles)]
        else:
            self._step(sd, self._pending, self._pending_cov, self._motion_ok)
        self._scans.append(sd)
        self._k += 1
        self._pending = np.zeros(3)
        self._pending_cov = np.zeros((3, 3))
        self._motion_ok = True
        return True

    @staticmethod
    def _world(sd: _ScanData, pose: FloatArray) -> FloatArray:
        """The reference points (M, 2) of a stored scan placed at ``pose`` (3,), world frame."""
        return se2_transform_points(pose, sd.points)

    def _chained(self, chosen: Sequence[int]) -> tuple[BoolArray, IntArray]:
        """Chain starts and row offsets of the stored scans ``chosen``, concatenated (see :func:`crop_chains`)."""
        starts = [self._scans[j].starts for j in chosen]
        off = np.zeros(len(chosen) + 1, dtype=np.int64)
        off[1:] = np.cumsum([s.shape[0] for s in starts])
        return (np.concatenate(starts) if starts else np.zeros(0, dtype=np.bool_)), off

    def _placed(self, i: int, chosen: Sequence[int]) -> tuple[FloatArray, BoolArray, IntArray]:
        """Particle i's stored scans ``chosen`` placed at its poses: the world points concatenated, their chain
        starts and row offsets (what :meth:`_table` takes)."""
        starts, off = self._chained(chosen)
        return np.concatenate([self._world(self._scans[j], self._poses[i, j]) for j in chosen]), starts, off

    def _table(
        self, world: FloatArray, starts: BoolArray, off: IntArray, box: tuple[float, float, float, float]
    ) -> LikelihoodTable | None:
        """The likelihood table of scans' world points (concatenated, rows ``off``) cropped to ``box``, or None
        with fewer than the proposal's ``min_points`` points in it."""
        return cropped_table(world, starts, off, box, self.cfg.proposal)

    def _old_scans(self, i: int, center: FloatArray) -> list[int]:
        """Particle i's scans older than ``loop_gap_scans`` within ``ref_radius_m`` of ``center``, nearest first
        (at most ``ref_max_old_scans``), returned in index order."""
        c = self.cfg
        old_n = self._k - c.loop_gap_scans
        if old_n <= 0 or c.ref_max_old_scans == 0:
            return []
        poses = self._poses[i, :old_n]
        d = np.hypot(poses[:, 0] - center[0], poses[:, 1] - center[1])
        near = np.flatnonzero(d < c.ref_radius_m)
        if near.size > c.ref_max_old_scans:
            near = near[np.argsort(d[near], kind="stable")[: c.ref_max_old_scans]]
        return sorted(int(v) for v in near)

    def _history_key(self, i: int, scans: list[int]) -> bytes:
        """Particle i's poses of the stored ``scans``, with their indices, as a key: particles with equal keys
        (copies made by resampling) place those scans alike and share their tables."""
        return np.asarray(scans, dtype=np.int64).tobytes() + self._poses[i, scans].tobytes()

    def _box(self, q: FloatArray, center: FloatArray, margin_m: float) -> tuple[float, float, float, float]:
        """Bounding box (x0, y0, x1, y1) of the query points (Q, 2) placed at ``center``, grown by ``margin_m``."""
        w = se2_transform_points(center, q)
        lo = w.min(axis=0) - margin_m
        hi = w.max(axis=0) + margin_m
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def _window_cfg(self, win_xy: float, win_t: float) -> MatchConfig:
        """The proposal's matcher with the window (win_xy m, win_t rad), cached (the same few windows recur)."""
        key = (win_xy, win_t)
        w = self._wcfg.get(key)
        if w is None:
            if len(self._wcfg) > 4096:
                self._wcfg.clear()
            w = dataclasses.replace(self.cfg.proposal, window_xy_m=win_xy, window_theta_rad=win_t)
            self._wcfg[key] = w
        return w

    def _step(self, sd: _ScanData, d: FloatArray, cov_d: FloatArray, motion_ok: bool) -> None:
        """One processed scan: predict, match every particle (local, then loop), propose, weigh, resample."""
        query = Query.from_points(sd.query, self.cfg.proposal)
        pred = self._predict(d, cov_d, motion_ok)
        local = self._local_matches(query, pred)
        loop = self._loop_matches(query, local, self._loop_tables(query, d, local))
        prop = self._propose(pred, local, loop)
        resampled = self._update(sd, prop)
        cnt = self.counters
        cnt.matches += local.n_matched
        cnt.loop_matches += loop.n_matched
        cnt.loop_accepted += prop.loop_accepted
        cnt.failed_matches += len(prop.failures)
        for why in prop.failures:
            cnt.failure_reasons[why] = cnt.failure_reasons.get(why, 0) + 1
        cnt.resamples += int(resampled)

    def _predict(self, d: FloatArray, cov_d: FloatArray, motion_ok: bool) -> _Prediction:
        """Each particle's pose moved by the motion ``d`` (3,), its covariance (``cov_d`` scaled and floored,
        rotated into the world), and the proposal's matcher with a window of ``proposal_window_sigmas`` of
        it (the laser odometry's wide window when no match measured the motion)."""
        c = self.cfg
        k = self._k
        cov_d = cov_d * c.motion_cov_scale + np.diag(
            [c.motion_floor_xy_m**2, c.motion_floor_xy_m**2, c.motion_floor_theta_rad**2]
        )
        wide = c.laser_odometry
        poses: list[FloatArray] = []
        covs: list[FloatArray] = []
        cfgs: list[MatchConfig] = []
        for i in range(c.particles):
            x_prev = self._poses[i, k - 1]
            cov_pred = _rot_cov(cov_d, float(x_prev[2]))
            s_xy = math.sqrt(max(cov_pred[0, 0], cov_pred[1, 1]))
            s_t = math.sqrt(cov_pred[2, 2])
            if motion_ok:
                win_xy = min(max(c.proposal_window_sigmas * s_xy, c.window_xy_min_m), c.window_xy_max_m)
                win_t = min(max(c.proposal_window_sigmas * s_t, c.window_theta_min_rad), c.window_theta_max_rad)
            else:
                win_xy, win_t = wide.window_xy_m, wide.window_theta_rad
            poses.append(se2_compose(x_prev, d))
            covs.append(cov_pred)
            cfgs.append(self._window_cfg(win_xy, win_t))
        return _Prediction(tuple(poses), tuple(covs), tuple(cfgs))

    def _local_matches(self, query: Query, pred: _Prediction) -> _LocalMatches:
        """Each particle's scan matched against its last ``ref_recent_scans`` scans (and, with
        ``local_map_old_scans``, its old scans near the prediction), around its prediction, on the threads;
        copies made by resampling share their recent poses, hence table and match: one each."""
        c = self.cfg
        pc = c.proposal
        n, k = c.particles, self._k
        q = query.points
        dsat = -pc.sigma_m * math.log(pc.score_floor)
        recent = list(range(max(0, k - c.ref_recent_scans), k))
        recent_starts, recent_off = self._chained(recent)
        olds: list[list[int]] = [[] for _ in range(n)]
        if c.local_map_old_scans:
            for i in range(n):
                old = self._old_scans(i, pred.poses[i])
                olds[i] = old if len(old) >= c.loop_min_old_scans else []

        def local(i: int) -> MatchResult | None:
            if q.shape[0] < pc.min_points:
                return None
            world = self._recent_world[i]
            pts = np.concatenate(world) if len(world) > 1 else world[0]
            wcfg = pred.window_cfgs[i]
            starts, off = recent_starts, recent_off
            if olds[i]:
                old_pts, old_starts, old_off = self._placed(i, olds[i])
                pts = np.concatenate([pts, old_pts])
                starts = np.concatenate([recent_starts, old_starts])
                off = np.concatenate([recent_off, recent_off[-1] + old_off[1:]])
            box = self._box(q, pred.poses[i], wcfg.window_xy_m + dsat + c.local_box_margin_m)
            table = self._table(pts, starts, off, box)
            return None if table is None else match_query(table, query, pred.poses[i], wcfg)

        rep = _first_of_each(
            [self._poses[i, recent[0] : k].tobytes() + self._history_key(i, olds[i]) for i in range(n)]
        )
        uniq = sorted(set(rep))
        done = dict(zip(uniq, _parallel_map(c.threads, local, uniq), strict=True))
        results = tuple(done[rep[i]] for i in range(n))
        return _LocalMatches(results, tuple(rep), sum(r is not None for r in results))

    def _loop_tables(self, query: Query, d: FloatArray, local: _LocalMatches) -> _LoopTables:
        """For each particle with a good local match, the table of its scans older than ``loop_gap_scans``
        near the best particle's prediction (at least ``loop_min_old_scans``), or None; one table per distinct
        history of those scans (resampled particles share their old poses exactly), on the threads."""
        c = self.cfg
        pc = c.proposal
        n, k = c.particles, self._k
        q = query.points
        keys: list[bytes | None] = [None] * n
        if not q.size:
            return _LoopTables(tuple(keys), (None,) * n)
        dsat = -pc.sigma_m * math.log(pc.score_floor)
        center_best = se2_compose(self._poses[self._best(), k - 1], d)
        loop_box = self._box(q, center_best, c.loop_window_xy_m + c.window_xy_max_m + dsat + c.loop_box_margin_m)
        first: dict[bytes, tuple[int, list[int]]] = {}
        for i in range(n):
            r = local.results[i]
            if r is not None and r.ok:
                old = self._old_scans(i, center_best)
                if len(old) >= c.loop_min_old_scans:
                    key = self._history_key(i, old)
                    keys[i] = key
                    first.setdefault(key, (i, old))

        def loop_table(item: tuple[int, list[int]]) -> LikelihoodTable | None:
            i, old = item
            return self._table(*self._placed(i, old), loop_box)

        tables = dict(zip(first, _parallel_map(c.threads, loop_table, list(first.values())), strict=True))
        return _LoopTables(tuple(keys), tuple(None if kk is None else tables[kk] for kk in keys))

    def _loop_matches(self, query: Query, local: _LocalMatches, loops: _LoopTables) -> _LoopMatches:
        """Each particle with a loop table matched against it around its local match, in the loop window, on
        the threads (the same table and the same local match give the same result: one each)."""
        n = self.cfg.particles
        need = [i for i in range(n) if loops.tables[i] is not None]

        def loop_match(i: int) -> MatchResult:
            r = local.results[i]
            table = loops.tables[i]
            assert r is not None and table is not None
            return match_query(table, query, r.pose_xyt, self._lcfg)

        lrep = [need[j] for j in _first_of_each([(loops.keys[i], local.groups[i]) for i in need])]
        lneed = sorted(set(lrep))
        ldone = dict(zip(lneed, _parallel_map(self.cfg.threads, loop_match, lneed), strict=True))
        results: list[MatchResult | None] = [None] * n
        for i, j in zip(need, lrep, strict=True):
            results[i] = ldone[j]
        return _LoopMatches(tuple(results), len(need))

    def _propose(self, pred: _Prediction, local: _LocalMatches, loop: _LoopMatches) -> _Proposal:
        """Each particle's new pose drawn from its proposal and its log-weight increment, in particle order
        (the random draws do not depend on the threads): the loop match alone when it is accepted, else the
        Gaussian product of the local match and the prediction, else the prediction (Grisetti 2007 §III)."""
        c = self.cfg
        n = c.particles
        floor_nats = math.log(c.proposal.score_floor)
        new_poses = np.zeros((n, 3))
        dlogw = np.zeros(n)
        accepted = 0
        failures: list[str] = []
        for i in range(n):
            p_i = pred.poses[i]
            cov_pred = pred.covs[i]
            res = local.results[i]
            lres = loop.results[i]
            if (
                lres is not None
                and res is not None
                and lres.ok
                and lres.score_per_point >= c.loop_accept_ratio * res.score_per_point
                and lres.inlier_fraction >= c.loop_min_inlier_fraction
            ):
                accepted += 1
                mean = lres.pose_xyt.copy()
                cov_prop = lres.covariance
                dlogw[i] = c.weight_effective_points / max(lres.n_points, 1) * lres.score
                if c.loop_motion_penalty:
                    # How far the closure moved the pose from the prediction, against a drift of a fraction
                    # of the loop window: a particle that jumps where the others do not loses weight.
                    jump = lres.pose_xyt - p_i
                    jump[2] = float(wrap_angle(jump[2]))
                    s_xy = (c.loop_window_xy_m / c.loop_window_sigmas) ** 2
                    s_l = cov_pred + np.diag([s_xy, s_xy, (c.loop_window_theta_rad / c.loop_window_sigmas) ** 2])
                    dlogw[i] -= 0.5 * float(jump @ np.linalg.solve(s_l, jump))
            elif res is not None and (
                res.ok
                or (c.accept_degenerate_matches and res.failure is MatchFailure.DEGENERATE and _is_pd(res.covariance))
            ):
                diff = res.pose_xyt - p_i
                diff[2] = float(wrap_angle(diff[2]))
                cov_m = res.covariance
                info_m = np.linalg.inv(cov_m)
                cov_prop = np.linalg.inv(info_m + np.linalg.inv(cov_pred))
                mean = p_i + cov_prop @ (info_m @ diff)
                s_tot = cov_m + cov_pred
                log_norm = -0.5 * float(diff @ np.linalg.solve(s_tot, diff))
                if not c.loop_motion_penalty:
                    log_norm -= 0.5 * math.log(max(float(np.linalg.det(s_tot)), 1e-300))
                dlogw[i] = c.weight_effective_points / max(res.n_points, 1) * res.score + log_norm
            else:
                failures.append("no match" if res is None else res.failure.value)
                mean = p_i
                cov_prop = cov_pred
                dlogw[i] = c.weight_effective_points * floor_nats
            cov_prop = 0.5 * (cov_prop + cov_prop.T)
            try:
                chol = np.linalg.cholesky(cov_prop)
            except np.linalg.LinAlgError:
                chol = np.diag(np.sqrt(np.maximum(np.diag(cov_prop), 0.0)))
            x = mean + c.proposal_sample_scale * (chol @ self._rng.standard_normal(3))
            x[2] = float(wrap_angle(x[2]))
            new_poses[i] = x
        return _Proposal(new_poses, dlogw, accepted, tuple(failures))

    def _update(self, sd: _ScanData, prop: _Proposal) -> bool:
        """Store the new poses and the scan placed at them, add the weights, and resample (systematic) when
        N_eff / N falls below ``resample_threshold`` (Grisetti 2007 §IV); returns whether it resampled."""
        c = self.cfg
        n, k = c.particles, self._k
        self._poses[:, k] = prop.poses
        # Each particle's recent scans in the world, placed once (the local stage reads them ref_recent_scans times).
        keep = c.ref_recent_scans - 1
        for i in range(n):
            ring = self._recent_world[i][-keep:] if keep > 0 else []
            ring.append(self._world(sd, self._poses[i, k]))
            self._recent_world[i] = ring
        self._logw = self._logw + prop.dlogw
        self._logw -= self._logw.max()
        self._acc = self._acc + prop.dlogw
        if self.neff >= c.resample_threshold * n:
            return False
        idx = systematic_resample(self.weights, self._rng)
        self._poses[:, : k + 1] = self._poses[idx, : k + 1]
        self._recent_world = [self._recent_world[j] for j in idx]
        self._logw = np.zeros(n)
        self._acc = self._acc[idx]
        return True
