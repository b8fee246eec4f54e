"""The limit of a lockstep step: a bare rclpy ping-pong with the graph's per-step messages.

One process plays the plant (publishes /clock and a JointState of the state's size, waits for
the answer), the other the controller (answers each state with a two-effort JointState, and
subscribes to /clock as a use_sim_time node does). Same QoS and executor as the graph; no model,
no law, no conversion. ``python -m benchmarks.pingpong ping|pong|pong-lean STEPS``; ping prints
the mean round trip in microseconds over all steps after the first 100.

``pong-lean`` is the same node served as the controllers are (``node_main.spin_per_step``): its
state subscription waited on alone, the node's other entities every 10 ms; ``pong`` is what
rclpy's executor alone gives.
"""
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from platform_sim import contract
from platform_sim.loop_entities import ServedOutsideExecutors
from platform_sim.node_main import spin_per_step

QOS = QoSProfile(depth=contract.PER_STEP_HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def _state(k: int) -> JointState:
    msg = JointState()
    msg.header.stamp.nanosec = k
    msg.name = list(contract.STATE_JOINTS)
    msg.position = [0.0] * 8
    msg.velocity = [0.0] * 8
    msg.effort = [0.0] * 8
    return msg


def ping(steps: int) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_ping")
    clock_pub = node.create_publisher(Clock, contract.CLOCK_TOPIC, QOS)
    state_pub = node.create_publisher(JointState, contract.STATE_TOPIC, QOS)
    received = [0]
    started = [0.0]
    done = Future()

    def on_command(msg: JointState) -> None:
        if msg.header.stamp.nanosec != received[0]:
            return
        received[0] += 1
        if received[0] == 100:
            started[0] = time.perf_counter()
        if received[0] == steps:
            done.set_result((time.perf_counter() - started[0]) / (steps - 100))
            return
        clock_pub.publish(Clock())
        state_pub.publish(_state(received[0]))

    def resend_first() -> None:  # until answered: messages before matching are lost
        if received[0] == 0:
            clock_pub.publish(Clock())
            state_pub.publish(_state(0))

    node.create_subscription(JointState, contract.COMMAND_TOPIC, on_command, QOS)
    node.create_timer(0.1, resend_first)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not done.done():  # as the runner hosts the plant (see experiment_runner/graph.py)
        executor.spin_once()
    print(f"{done.result() * 1e6:.1f}", flush=True)
    rclpy.shutdown()


def pong(lean: bool = False) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_pong")
    node.create_subscription(Clock, contract.CLOCK_TOPIC, lambda msg: None, QOS)
    command_pub = node.create_publisher(JointState, contract.COMMAND_TOPIC, QOS)

    def on_state(msg: JointState) -> None:
        answer = JointState()
        answer.header.stamp = msg.header.stamp
        answer.name = list(contract.MOTOR_JOINTS)
        answer.effort = [0.0, 0.0]
        command_pub.publish(answer)

    state_sub = node.create_subscription(JointState, contract.STATE_TOPIC, on_state, QOS,
                                         callback_group=ServedOutsideExecutors() if lean else None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if lean:
            spin_per_step(executor, [state_sub])
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    rclpy.try_shutdown()


if __name__ == "__main__":
    if sys.argv[1] == "ping":
        ping(int(sys.argv[2]))
    else:
        pong(lean=sys.argv[1] == "pong-lean")
