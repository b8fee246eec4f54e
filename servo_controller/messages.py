"""Reference trajectories as trajectory_msgs/JointTrajectory, both ways (the only such place)."""
import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from platform_sim import contract
from platform_sim.messages import BadMessage, to_ns, to_stamp
from servo_controller.reference import SampledTrajectory

_NS = 1_000_000_000


def trajectory_message(trajectory: SampledTrajectory, start_ns: int = 0) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = to_stamp(start_ns)
    msg.header.frame_id = contract.STATE_FRAME
    msg.joint_names = list(contract.REFERENCE_JOINTS)
    points = []
    for t, p, v, a in zip(trajectory.time_ns.tolist(), trajectory.position.tolist(),
                          trajectory.velocity.tolist(), trajectory.acceleration.tolist(),
                          strict=True):
        offset = t - start_ns
        points.append(JointTrajectoryPoint(
            positions=p, velocities=v, accelerations=a,
            time_from_start=Duration(sec=offset // _NS, nanosec=offset % _NS)))
    msg.points = points
    return msg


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
