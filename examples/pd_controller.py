"""A controller of your own for the emulated platform: plain rclpy, standard messages only.

A PD law with acceleration feed-forward on the travel, the same force on both motors. It
answers every /platform/state with one /servo/command stamped with that state's stamp (the
lockstep contract: the plant advances when it has that answer). Nothing here comes from the
servo-emulator packages; see the README, "Your own controller (or plant)".

    experiment-runner --controller external --set external_package=my_package \
        --set external_executable=pd_controller --output results/mine
"""
import bisect

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

MASS_KG, KP_N_M, KD_N_S_M = 7.0, 2.5e5, 1.9e3  # about 30 Hz of bandwidth on a 7 kg platform


class PdController(Node):
    def __init__(self):
        super().__init__("pd_controller")
        self.frame_id = self.declare_parameter("frame_id", "").value
        self.reference = None
        self.publisher = self.create_publisher(JointState, "/servo/command", 10)
        self.create_subscription(JointState, "/platform/state", self.on_state, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(JointTrajectory, "/experiment/trajectory", self.on_reference,
                                 latched)

    def on_reference(self, msg):
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
        self.reference = (times, msg.points, msg.joint_names.index("platform_y"))

    def on_state(self, state):
        if self.reference is None:
            return
        times, points, j = self.reference
        t = state.header.stamp.sec + state.header.stamp.nanosec * 1e-9
        p = points[min(bisect.bisect_left(times, t - 1e-7), len(points) - 1)]
        i = state.name.index("platform_y")
        force = (MASS_KG * p.accelerations[j] + KP_N_M * (p.positions[j] - state.position[i])
                 + KD_N_S_M * (p.velocities[j] - state.velocity[i]))
        self.publisher.publish(self.command(state.header.stamp, force / 2, force / 2))

    def command(self, stamp, force_1, force_2):
        msg = JointState(name=["motor_1", "motor_2"], effort=[force_1, force_2])
        msg.header.stamp, msg.header.frame_id = stamp, self.frame_id
        return msg


def main():
    rclpy.init()
    node = PdController()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C, ros2 launch's stop
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
