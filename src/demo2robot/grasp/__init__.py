"""Grasp adaption (paper §V-A): from demonstrated hand poses to a robot grasp ``x_g*``."""

from demo2robot.grasp.antipodal import sample_antipodal
from demo2robot.grasp.gripper import DEFAULT_GRIPPER, GripperSpec, load_gripper, presets
from demo2robot.grasp.objects import ObjectModel, load_object, object_from_mesh
from demo2robot.grasp.quality import (
    Evaluation,
    GraspOptions,
    collides,
    demonstrated_grasps,
    evaluate,
    load_demonstrated_grasps,
)
from demo2robot.grasp.search import GraspResult, InfeasibleGrasp, adapt_grasp, score_grasp

__all__ = [
    "DEFAULT_GRIPPER",
    "Evaluation",
    "GraspOptions",
    "GraspResult",
    "GripperSpec",
    "InfeasibleGrasp",
    "ObjectModel",
    "adapt_grasp",
    "collides",
    "demonstrated_grasps",
    "evaluate",
    "load_demonstrated_grasps",
    "load_gripper",
    "load_object",
    "object_from_mesh",
    "presets",
    "sample_antipodal",
    "score_grasp",
]
