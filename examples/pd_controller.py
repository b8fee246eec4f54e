"""A controller of your own for the emulated platform: plain rclpy, standard messages only.

A PD law with acceleration feed-forward on the travel, the same force on both motors. It
answers every /platform/state with one /servo/command stamped with that state's stamp (the
lockstep contract: the plant advances when it has that answer). Nothing here comes from the
servo-emulator packages; see the README, "Your own controller (or plant)".

    experiment-runner --controller external --set external_package=my_package \
        --set external_executable=pd_controller --output results/mine
"""
import signal

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C and ros2 launch's stop; its escalation
stopping: list[int] = []  # the stop signal received


def on_stop_signal(signum, frame):
    """Only note it: the spin loop below sees it within 0.1 s and closes in order. Raising
    KeyboardInterrupt here, as Python's default does, can land inside rclpy's own code (a
    message conversion: RuntimeError 'Unable to convert call argument'), and rclpy's handler
    shuts the context down under the spin (ExternalShutdownException, RCLError). Later
    signals change nothing."""
    stopping.append(signum)


for stop_signal in STOP_SIGNALS:  # first of all: a stop while importing is clean too
    signal.signal(stop_signal, on_stop_signal)

import bisect

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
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
        print(f"pd_controller: reference of {len(times)} points", flush=True)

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


def main() -> int:
    if stopping:  # stopped while importing
        print("pd_controller: stopped while starting", flush=True)
        return 0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # ours alone: see above
    node = PdController()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stopping:
            executor.spin_once(timeout_sec=0.1)
    finally:  # in this order: executor, node, context
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print("pd_controller: stopped", flush=True)
    return 0


if __name__ == "__main__":
    code = main()
    for stop_signal in STOP_SIGNALS:  # ignored from here: Python, exiting, would put their
        signal.signal(stop_signal, signal.SIG_IGN)  # default action back (exit -2, -15)
    raise SystemExit(code)
