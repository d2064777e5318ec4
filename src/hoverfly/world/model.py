"""The 3D world model: a set of vertical prisms between a floor and a ceiling.

A prism is a simple polygon footprint in the world x-y plane (metres) extruded
between ``z_min_m`` and ``z_max_m``.  Walls, columns, desks, shelves and plants are
all prisms; a desk top is a thin prism at 0.72-0.75 m, so a laser slice at 0.5 m
passes under it and one at 1.5 m passes over it.

Frames: the world frame has z up; heights are above the world origin, the floor
at ``floor_z_m`` and the ceiling at ``ceiling_z_m``.

Each prism has a ``material`` (:data:`MATERIALS`) that only the laser sees; collisions treat
every prism as solid.  ``opaque`` returns the beam diffusely where it hits (every built-in
world); ``absorber`` returns nothing (black felt, dark glossy paint); ``glass`` and ``mirror``
return the beam only near normal incidence, otherwise glass lets it through to whatever is
behind and a mirror reflects it specularly (the range is then the whole folded path).  The
laser's ``specular_return_cos_min`` sets "near normal"; :mod:`hoverfly.world.raycast` casts it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MATERIALS = ("opaque", "glass", "mirror", "absorber")
"""What a surface does to a laser beam; the index of each is its code in the ray caster's kernel."""


class WorldError(ValueError):
    """A world that cannot be built or read; the message names where and why."""


def polygon_signed_area(xy: FloatArray) -> float:
    """Signed area (m^2) of a polygon given as (N, 2) vertices; > 0 if counter-clockwise."""
    x = xy[:, 0]
    y = xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


@dataclass(frozen=True)
class Prism:
    """A vertical prism: footprint polygon (N, 2) in metres, counter-clockwise, from z_min_m to z_max_m.

    ``material`` is one of :data:`MATERIALS` (what the laser sees; see the module docstring).
    """

    footprint_xy_m: FloatArray
    z_min_m: float
    z_max_m: float
    kind: str = "wall"
    name: str = ""
    material: str = "opaque"

    def __post_init__(self) -> None:
        if self.material not in MATERIALS:
            raise WorldError(
                f"prism {self.name or self.kind!r}: material {self.material!r}: must be one of {list(MATERIALS)}"
            )
        xy = np.asarray(self.footprint_xy_m, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 3:
            raise WorldError(
                f"prism {self.name or self.kind!r}: footprint must be at least 3 (x, y) points, got shape {xy.shape}"
            )
        if not np.all(np.isfinite(xy)):
            raise WorldError(f"prism {self.name or self.kind!r}: footprint has non-finite values")
        if not (self.z_max_m > self.z_min_m):
            raise WorldError(
                f"prism {self.name or self.kind!r}: z_max_m ({self.z_max_m}) must be greater than "
                f"z_min_m ({self.z_min_m})"
            )
        area = polygon_signed_area(xy)
        if abs(area) < 1e-9:
            raise WorldError(f"prism {self.name or self.kind!r}: footprint has zero area")
        if area < 0:
            xy = xy[::-1].copy()
        xy.setflags(write=False)
        object.__setattr__(self, "footprint_xy_m", xy)
        object.__setattr__(self, "z_min_m", float(self.z_min_m))
        object.__setattr__(self, "z_max_m", float(self.z_max_m))

    @staticmethod
    def box(
        x_min: float,
        y_min: float,
        x_max: float,
        y_max: float,
        z_min_m: float,
        z_max_m: float,
        kind: str = "wall",
        name: str = "",
        material: str = "opaque",
    ) -> Prism:
        """An axis-aligned box prism."""
        xy = np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]], dtype=np.float64)
        return Prism(xy, z_min_m, z_max_m, kind, name, material)

    @staticmethod
    def segment_wall(
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        thickness_m: float,
        z_min_m: float,
        z_max_m: float,
        kind: str = "wall",
        name: str = "",
        material: str = "opaque",
    ) -> Prism:
        """A straight wall of the given thickness centred on the segment (x0, y0)-(x1, y1)."""
        d = np.array([x1 - x0, y1 - y0], dtype=np.float64)
        length = float(np.hypot(d[0], d[1]))
        if length <= 0:
            raise WorldError(f"wall {name!r}: zero-length segment")
        n = np.array([-d[1], d[0]]) / length * (0.5 * thickness_m)
        p0 = np.array([x0, y0])
        p1 = np.array([x1, y1])
        xy = np.array([p0 - n, p1 - n, p1 + n, p0 + n])
        return Prism(xy, z_min_m, z_max_m, kind, name, material)

    @staticmethod
    def cylinder(
        cx: float,
        cy: float,
        radius_m: float,
        z_min_m: float,
        z_max_m: float,
        kind: str = "column",
        name: str = "",
        sides: int = 16,
        material: str = "opaque",
    ) -> Prism:
        """A vertical cylinder approximated by a regular polygon with `sides` sides."""
        a = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
        xy = np.column_stack([cx + radius_m * np.cos(a), cy + radius_m * np.sin(a)])
        return Prism(xy, z_min_m, z_max_m, kind, name, material)


@dataclass(frozen=True)
class World:
    """A named 3D indoor world: prisms between a floor and a ceiling.

    ``start_xyz_yaw`` is the declared start pose (x m, y m, z m, yaw rad) of a flight.
    """

    name: str
    prisms: tuple[Prism, ...]
    floor_z_m: float = 0.0
    ceiling_z_m: float = 3.0
    start_xyz_yaw: tuple[float, float, float, float] | None = None
    description: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not (self.ceiling_z_m > self.floor_z_m):
            raise WorldError(
                f"world {self.name!r}: ceiling_z_m ({self.ceiling_z_m}) must be above floor_z_m ({self.floor_z_m})"
            )
        object.__setattr__(self, "prisms", tuple(self.prisms))

    def bounds_xy_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of every prism footprint, in metres."""
        if not self.prisms:
            return (0.0, 0.0, 0.0, 0.0)
        allxy = np.concatenate([p.footprint_xy_m for p in self.prisms])
        lo = allxy.min(axis=0)
        hi = allxy.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def with_materials(world: World, rules: tuple[tuple[str, str], ...]) -> World:
    """``world`` with each prism's material set by the last of ``rules`` whose pattern matches it.

    A rule is (pattern, material): a shell pattern (``fnmatch``: ``*``, ``?``, ``[...]``) matched
    against the prism's name, or against ``kind:<kind>`` (so ``kind:cabinet`` names every cabinet).
    Prisms no rule matches keep their material; the geometry is untouched.
    """
    import dataclasses
    from fnmatch import fnmatchcase

    for pattern, material in rules:
        if material not in MATERIALS:
            raise WorldError(f"material rule {pattern!r}: material {material!r}: must be one of {list(MATERIALS)}")
    if not rules:
        return world
    prisms = []
    for p in world.prisms:
        m = p.material
        for pattern, material in rules:
            if fnmatchcase(p.name, pattern) or fnmatchcase(f"kind:{p.kind}", pattern):
                m = material
        prisms.append(p if m == p.material else dataclasses.replace(p, material=m))
    return dataclasses.replace(world, prisms=tuple(prisms))
