"""A fixed-base arm: models (the built-in Franka Panda, a user's MJCF or URDF), forward
kinematics, inverse kinematics over TCP trajectories (mink), and retiming to velocity limits."""

from demo2robot.arm.ik import (
    IKOptions,
    IKResult,
    JointTrajectory,
    Unreachable,
    joint_trajectory,
    retime,
    solve_trajectory,
    time_scaling,
)
from demo2robot.arm.model import PANDA, Robot, flange_pose, load_robot, panda_mjcf, tcp_pose

__all__ = [
    "PANDA",
    "IKOptions",
    "IKResult",
    "JointTrajectory",
    "Robot",
    "Unreachable",
    "flange_pose",
    "joint_trajectory",
    "load_robot",
    "panda_mjcf",
    "retime",
    "solve_trajectory",
    "tcp_pose",
    "time_scaling",
]
