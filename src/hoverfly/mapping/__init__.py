"""Mapping: occupancy grid with capped confidence (paper §5.3) and RBPF SLAM."""

from hoverfly.mapping.grid import GridConfig, OccupancyGrid

__all__ = ["GridConfig", "OccupancyGrid"]
