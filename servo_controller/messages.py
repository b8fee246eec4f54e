"""Reference trajectories from trajectory_msgs/JointTrajectory (rclpy side; the CDR layout both
ways is in servo_controller.trajectory_layout)."""
import numpy as np
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from platform_sim import contract
from platform_sim.messages import BadMessage, to_ns
from servo_controller.reference import SampledTrajectory
from servo_controller.trajectory_layout import trajectory_in_plain_layout

_NS = 1_000_000_000


def trajectory_from_message(msg: JointTrajectory) -> SampledTrajectory:
    """The sampled reference in a trajectory message; BadMessage if it is unusable."""
    if tuple(msg.joint_names) != contract.REFERENCE_JOINTS:
        raise BadMessage(f"trajectory joints {list(msg.joint_names)} != "
                         f"{list(contract.REFERENCE_JOINTS)}")
    if not msg.points:
        raise BadMessage("trajectory has no points")
    start = to_ns(msg.header.stamp)
    n = len(contract.REFERENCE_JOINTS)
    for i, p in enumerate(msg.points):
        if not (len(p.positions) == len(p.velocities) == len(p.accelerations) == n):
            raise BadMessage(f"trajectory point {i}: needs {n} positions, velocities and "
                             "accelerations")
    try:
        return SampledTrajectory(
            time_ns=np.array([start + p.time_from_start.sec * _NS + p.time_from_start.nanosec
                              for p in msg.points], dtype=np.int64),
            position=np.array([p.positions for p in msg.points], dtype=float),
            velocity=np.array([p.velocities for p in msg.points], dtype=float),
            acceleration=np.array([p.accelerations for p in msg.points], dtype=float))
    except ValueError as exc:
        raise BadMessage(f"trajectory rejected: {exc}") from None


def trajectory_from_cdr(cdr: bytes) -> SampledTrajectory:
    """The reference in a JointTrajectory's CDR bytes; BadMessage if it is unusable.

    Array copies for the layout ``trajectory_cdr`` writes; anything else goes through rclpy,
    with its error messages.
    """
    try:
        trajectory = trajectory_in_plain_layout(cdr)
    except ValueError as exc:
        raise BadMessage(f"trajectory rejected: {exc}") from None
    if trajectory is not None:
        return trajectory
    try:
        msg = deserialize_message(cdr, JointTrajectory)
    except Exception as exc:  # noqa: BLE001 - any failure means: not a JointTrajectory
        raise BadMessage(f"not a valid JointTrajectory ({exc})") from None
    return trajectory_from_message(msg)
