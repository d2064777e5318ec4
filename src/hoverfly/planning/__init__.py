"""Planning (paper §5.4): cost map, DP planner, frontiers with I_UR / I_SU, exploration, reactive check.

See docs/planning.md.  Data flow: an occupancy map (:class:`GridView` of a
:class:`~hoverfly.mapping.grid.OccupancyGrid`) -> :func:`build_costmap` -> :func:`plan`
(CARMEN-style DP) and :class:`Explorer` (frontier goals) -> a timed :class:`Plan`; the
reactive :func:`check_scan` runs on every raw scan.
"""

from hoverfly.planning.costmap import Costmap, CostmapConfig, GridView, as_view, build_costmap
from hoverfly.planning.dp import Plan, PlanFailure, PlannerConfig, PlanRefusal, cost_to_goal, plan, try_plan
from hoverfly.planning.exploration import ExplorationDecision, Explorer, ExplorerConfig, NoGoal
from hoverfly.planning.frontiers import (
    FrontierConfig,
    FrontierGoal,
    FrontierRegion,
    choose_goals,
    extract_frontiers,
    information_localization,
    information_unexplored,
    simulate_scan,
)
from hoverfly.planning.reactive import ReactiveConfig, ReactiveDecision, check_ranges, check_scan

__all__ = [
    "Costmap",
    "CostmapConfig",
    "ExplorationDecision",
    "Explorer",
    "ExplorerConfig",
    "FrontierConfig",
    "FrontierGoal",
    "FrontierRegion",
    "GridView",
    "NoGoal",
    "Plan",
    "PlanFailure",
    "PlanRefusal",
    "PlannerConfig",
    "ReactiveConfig",
    "ReactiveDecision",
    "as_view",
    "build_costmap",
    "check_ranges",
    "check_scan",
    "choose_goals",
    "cost_to_goal",
    "extract_frontiers",
    "information_localization",
    "information_unexplored",
    "plan",
    "simulate_scan",
    "try_plan",
]
