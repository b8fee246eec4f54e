"""The topic contract of the graph, as plain data (no rclpy).

Everything that two nodes must agree on lives here: topic names, the order of the
joints in each message, and the meaning of each array entry. Units are SI; the
frame is REP-103 (x forward across the rails, y along the travel, z up), with
its origin at the platform's centroid in its home position.
"""
from dataclasses import dataclass

import numpy as np

CLOCK_TOPIC = "/clock"
STATE_TOPIC = "/platform/state"
COMMAND_TOPIC = "/servo/command"
TRAJECTORY_TOPIC = "/experiment/trajectory"
DIAGNOSTICS_TOPIC = "/diagnostics"
PLANT_HARDWARE_ID = "emulated_platform"  # hardware_id of the plant's /diagnostics status

STATE_FRAME = "platform_base"

# The frame's axes by name, as parameters take them (x, y, z in this order): words, not letters,
# because ROS's YAML (a params file, `-p name:=y`, a `ros2 param dump`) reads a bare y as true.
AXIS_NAMES = ("lateral", "travel", "vertical")

# Every publisher of a per-step topic keeps this many samples: in lockstep the loop's own
# readers are never more than one step behind, but a reader outside the loop (ros2 bag record,
# a Foxglove bridge) that lags gets a second of steps of slack before keep-last history
# overwrites what it was not yet delivered.
PER_STEP_HISTORY_DEPTH = 1000

# /platform/state, sensor_msgs/JointState: position (m or rad), velocity (m/s or rad/s),
# effort: the applied (limited, lagged) motor force in N at the two scale entries, 0 elsewhere.
STATE_JOINTS = (
    "platform_y",  # travel of the centroid along the rails
    "platform_yaw",  # rotation about z (the paper's xi)
    "platform_x",  # lateral displacement of the centroid
    "platform_z",  # vertical displacement of the centroid
    "platform_roll",  # rotation about x
    "platform_pitch",  # rotation about y
    "scale_1",  # linear scale beside motor 1 (quantised by the scale resolution)
    "scale_2",  # linear scale beside motor 2
)
Y, YAW, X, Z, ROLL, PITCH, SCALE_1, SCALE_2 = range(len(STATE_JOINTS))

# /servo/command, sensor_msgs/JointState: effort = motor force command in N, stamp = the
# stamp of the state message it answers.
MOTOR_JOINTS = ("motor_1", "motor_2")

# /experiment/trajectory, trajectory_msgs/JointTrajectory: positions, velocities and
# accelerations of the reference for the travel (m) and the yaw (rad).
REFERENCE_JOINTS = ("platform_y", "platform_yaw")


@dataclass(frozen=True)
class PlatformMeasurement:
    """One state message's content: what the plant publishes once per control period."""

    time_ns: int
    position: np.ndarray  # (8,), ordered as STATE_JOINTS
    velocity: np.ndarray  # (8,)
    applied_force_n: np.ndarray  # (2,), motor 1 and motor 2
