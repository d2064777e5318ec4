"""3D indoor worlds: prisms, built-in worlds, world files, floor plans and ray casting."""

from hoverfly.world.model import Prism, World, WorldError

__all__ = ["Prism", "World", "WorldError"]

from hoverfly.world.builtin import BUILTIN_WORLDS, builtin_world
from hoverfly.world.files import load_world_file, save_world_file
from hoverfly.world.floorplan import load_floorplan
from hoverfly.world.occupancy import OccupancyTruth, true_occupancy
from hoverfly.world.raycast import RaycastIndex, cast_rays, cast_rays_reference, collides, collides_reference
from hoverfly.world.resolve import resolve_world

__all__ += [
    "BUILTIN_WORLDS",
    "OccupancyTruth",
    "builtin_world",
    "load_floorplan",
    "load_world_file",
    "resolve_world",
    "save_world_file",
    "true_occupancy",
]

__all__ += ["RaycastIndex", "cast_rays", "cast_rays_reference", "collides", "collides_reference"]
