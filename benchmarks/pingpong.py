"""The limit of a lockstep step: a bare rclpy ping-pong with the graph's per-step messages.

One process plays the plant (publishes /clock and a JointState of the state's size, waits for
the answer), the other the controller (answers each state with a two-effort JointState, and
subscribes to /clock as a use_sim_time node does). Same QoS and executor as the graph; no model,
no law, no conversion. ``python -m benchmarks.pingpong ping|pong|pong-lean STEPS``; ping prints
the mean round trip in microseconds over all steps after the first 100.

``pong-lean`` is a counter-experiment for the cost of rclpy's executor: the same node, but its
state subscription is in a callback group no executor runs, waited on alone with rclpy's
low-level wait set (what the executor itself uses; rclpy 7.1 has no public one), and the
node's other entities get a zero-timeout executor pass every 10 ms.
"""
import sys
import time

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from platform_sim import contract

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


class _NotRunByExecutors(CallbackGroup):
    """Entities that executors leave out of their wait sets: served by a loop of their own."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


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
                                         callback_group=_NotRunByExecutors() if lean else None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if lean:
            _spin_lean(executor, node.context, state_sub)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    rclpy.try_shutdown()


def _spin_lean(executor: SingleThreadedExecutor, context, subscription,
               housekeeping_s: float = 0.01) -> None:
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
    next_housekeeping = time.monotonic()
    while context.ok():
        with subscription.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(subscription.handle)
            wait_set.wait(round(housekeeping_s * 1e9))
            if subscription.handle.pointer in wait_set.get_ready_entities("subscription"):
                while (taken := subscription.handle.take_message(subscription.msg_type,
                                                                  False)) is not None:
                    subscription.callback(taken[0])
        if time.monotonic() >= next_housekeeping:
            try:
                while True:  # everything the rest of the node has ready, then back
                    handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0)
                    handler()
            except TimeoutException:
                pass
            next_housekeeping = time.monotonic() + housekeeping_s


if __name__ == "__main__":
    if sys.argv[1] == "ping":
        ping(int(sys.argv[2]))
    else:
        pong(lean=sys.argv[1] == "pong-lean")
