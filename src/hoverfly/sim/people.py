"""People walking through a simulated world: moving vertical cylinders on back-and-forth paths.

Each person (``PeopleConfig``) is a cylinder of ``radius_m`` from the floor to ``height_m``.
Their paths are drawn once per flight from the seed: a start point uniformly in the world's
bounds that is clear of every prism (the whole cylinder, with 0.1 m to spare), enclosed (a
level ray in each of 8 directions meets a surface) and at least ``min_start_distance_m`` from
the vehicle's start; then ``legs`` straight legs in random headings, each cut short 0.2 m
before the first prism in its way and kept if at least 0.5 m long, ``path_length_m`` in all.
A person walks the path at ``speed_mps`` and turns back at its ends; while the vehicle is
within ``clearance_m`` of them (beyond both radii) they step back along the path, whichever way
takes them away from it, or wait where neither does.

The laser sees people (:func:`hoverfly.world.raycast.cast_rays_cylinders`, along each beam's
first leg, so not in mirrors); the simulator checks the vehicle against them for collisions.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hoverfly.sim.config import PeopleConfig
from hoverfly.world.raycast import RaycastIndex, cast_rays, cast_rays_cylinders, collides

FloatArray = NDArray[np.float64]

_SPARE_M = 0.1  # clearance of a person's cylinder from every prism where paths are drawn
_STOP_SHORT_M = 0.2  # a leg ends this far before the first prism in its way
_MIN_LEG_M = 0.5
_STEP_M = 0.1  # spacing of the collision checks along a leg
_ATTEMPTS = 400


class People:
    """The walkers of one flight; :meth:`advance` moves them, :meth:`positions_xy_m` says where they are."""

    def __init__(self, cfg: PeopleConfig, paths_xy_m: list[FloatArray], floor_z_m: float = 0.0) -> None:
        self.cfg = cfg
        self.paths_xy_m = paths_xy_m
        self.z_min_m = float(floor_z_m)
        self.z_max_m = float(floor_z_m) + cfg.height_m
        self._cum = [np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]) for p in paths_xy_m]
        self._s = np.zeros(len(paths_xy_m))
        self._t: float | None = None
        self._xy = np.array([p[0] for p in paths_xy_m], dtype=np.float64).reshape(-1, 2)

    @property
    def count(self) -> int:
        return len(self.paths_xy_m)

    @staticmethod
    def generate(
        cfg: PeopleConfig, index: RaycastIndex, start_xy_m: tuple[float, float], rng: np.random.Generator
    ) -> People:
        """Draw ``cfg.count`` paths through ``index.world`` (see the module docstring); fewer if no room is found."""
        world = index.world
        x0, y0, x1, y1 = world.bounds_xy_m()
        half_h = 0.5 * cfg.height_m
        zc = world.floor_z_m + half_h
        start = np.asarray(start_xy_m, dtype=np.float64)
        far = cfg.min_start_distance_m
        dirs8 = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)])
        z_ray = world.floor_z_m + min(1.0, 0.5 * cfg.height_m)

        def free(p: FloatArray) -> bool:
            return collides(index, np.array([p[0], p[1], zc]), cfg.radius_m + _SPARE_M, half_h - 1e-3) is None

        def clear_length(p: FloatArray, q: FloatArray) -> float:
            """How far from p towards q the person can walk (stopping short of the first prism)."""
            d = q - p
            length = float(np.hypot(d[0], d[1]))
            steps = max(1, math.ceil(length / _STEP_M))
            for k in range(1, steps + 1):
                c = p + d * (k / steps)
                if not free(c) or float(np.hypot(*(c - start))) < far:
                    return max(0.0, length * (k - 1) / steps - _STOP_SHORT_M)
            return length

        paths: list[FloatArray] = []
        for _ in range(cfg.count):
            for _attempt in range(_ATTEMPTS):
                p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
                if float(np.hypot(*(p - start))) < far or not free(p):
                    continue
                if not np.all(np.isfinite(cast_rays(index, np.array([p[0], p[1], z_ray]), dirs8, 1e3))):
                    continue  # outside the building
                pts = [p]
                remaining = cfg.path_length_m
                for leg in range(cfg.legs):
                    want = remaining / (cfg.legs - leg)
                    for _try in range(30):
                        a = rng.uniform(0.0, 2.0 * math.pi)
                        q = pts[-1] + want * np.array([math.cos(a), math.sin(a)])
                        got = clear_length(pts[-1], q)
                        if got >= _MIN_LEG_M:
                            pts.append(pts[-1] + (q - pts[-1]) * (got / want))
                            remaining -= got
                            break
                if len(pts) >= 2:
                    paths.append(np.array(pts))
                    break
        return People(cfg, paths, world.floor_z_m)

    def _at(self, i: int, s: float) -> FloatArray:
        cum = self._cum[i]
        total = float(cum[-1])
        u = s % (2.0 * total) if total > 0 else 0.0
        if u > total:
            u = 2.0 * total - u
        k = min(int(np.searchsorted(cum, u, side="right")) - 1, len(cum) - 2)
        f = (u - cum[k]) / max(cum[k + 1] - cum[k], 1e-12)
        p = self.paths_xy_m[i]
        return np.asarray(p[k] + f * (p[k + 1] - p[k]), dtype=np.float64)

    def advance(self, t_s: float, vehicle_xy_m: FloatArray, vehicle_radius_m: float) -> None:
        """Walk everyone on to time ``t_s``; within their clearance of the vehicle they back away or wait."""
        if self._t is None:
            self._t = t_s
            return
        dt = t_s - self._t
        self._t = t_s
        if dt <= 0.0:
            return
        keep = self.cfg.radius_m + vehicle_radius_m + self.cfg.clearance_m
        step = self.cfg.speed_mps * dt
        vx, vy = float(vehicle_xy_m[0]), float(vehicle_xy_m[1])
        for i in range(self.count):
            xy = self._xy[i]
            d = math.hypot(xy[0] - vx, xy[1] - vy)
            if d >= keep:
                self._s[i] += step
                self._xy[i] = self._at(i, float(self._s[i]))
                continue
            # Too close: step back along the path, whichever way takes them away from the vehicle, or wait.
            best_s, best_d = float(self._s[i]), d
            for s in (self._s[i] + step, self._s[i] - step):
                p = self._at(i, float(s))
                dp = math.hypot(p[0] - vx, p[1] - vy)
                if dp > best_d:
                    best_s, best_d = float(s), dp
            self._s[i] = best_s
            self._xy[i] = self._at(i, best_s)

    def positions_xy_m(self) -> FloatArray:
        """(K, 2) where the people stand now, world m."""
        return self._xy.copy()

    def cast(self, origins_world_m: FloatArray, directions_world: FloatArray) -> FloatArray:
        """(N,) distance (m) along each ray to the nearest person, +inf for none."""
        return cast_rays_cylinders(
            origins_world_m, directions_world, self._xy, self.cfg.radius_m, self.z_min_m, self.z_max_m
        )

    def collides(self, position_m: FloatArray, radius_m: float, half_height_m: float) -> str | None:
        """ "person i" if the vehicle's cylinder (centre, radius, half-height; m) overlaps person i, else None."""
        z_lo = float(position_m[2]) - half_height_m
        z_hi = float(position_m[2]) + half_height_m
        if z_hi <= self.z_min_m or z_lo >= self.z_max_m:
            return None
        for i in range(self.count):
            xy = self._xy[i]
            if math.hypot(xy[0] - position_m[0], xy[1] - position_m[1]) < radius_m + self.cfg.radius_m:
                return f"person {i}"
        return None
