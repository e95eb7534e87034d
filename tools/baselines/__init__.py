"""Baseline path planners the paper compares its path QP with (sec. 5.1, Test 1).

Every planner takes a :class:`PlanningScenario` and returns a :class:`PlannedPath` in road
coordinates; :func:`evaluate_path` measures all of them the same way. The proposed method is
reached through :func:`plan_path_qp` (the product's :class:`ecu.planning.path.PathPlanner`).

- :class:`ElasticBandPlanner` - elastic band on a hazard potential map (ref. 41);
- :class:`HarmonicPotentialPlanner` - streamline of a harmonic potential flow (ref. 50);
- :class:`RrtPlanner` - RRT with searching-angle constraints, shortcut and spline (ref. 51).
"""

from tools.baselines.common import (
    FreeSpace,
    PathMetrics,
    PlannedPath,
    PlanningScenario,
    curvature_profile,
    evaluate_path,
    plan_path_qp,
)
from tools.baselines.elastic_band import ElasticBandConfig, ElasticBandPlanner
from tools.baselines.harmonic_potential import HarmonicPotentialConfig, HarmonicPotentialPlanner
from tools.baselines.rrt import RrtConfig, RrtPlanner

__all__ = [
    "ElasticBandConfig",
    "ElasticBandPlanner",
    "FreeSpace",
    "HarmonicPotentialConfig",
    "HarmonicPotentialPlanner",
    "PathMetrics",
    "PlannedPath",
    "PlanningScenario",
    "RrtConfig",
    "RrtPlanner",
    "curvature_profile",
    "evaluate_path",
    "plan_path_qp",
]
