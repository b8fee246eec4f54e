"""The standalone Foxglove bridge's ROS side alone, as a counter-experiment for (g).

``python -m benchmarks.dds_reader polled|callbacks``: a process that reads the per-step topics
best effort until SIGINT, with no WebSocket server and no client: ``polled`` is the bridge's
own GraphGateway with a relay that drops everything (takes every 20 ms); ``callbacks`` a plain
rclpy subscriber woken per message, as ``ros2 topic echo`` is. What they cost the loop is what
one more DDS reader of the per-step topics costs, whatever reads it.
"""
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from experiment_runner.foxglove_bridge import BEST_EFFORT_QOS, PER_STEP_TOPICS, GraphGateway
from experiment_runner.player_node import message_class
from platform_sim.stopping import stop_on_signals


def main(mode: str) -> int:
    stop_on_signals()  # SIGINT raises KeyboardInterrupt here, not in rclpy's signal thread
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    try:
        if mode == "polled":
            # as a watched bridge's: reading every per-step topic
            gateway = GraphGateway(context, PER_STEP_TOPICS, lambda topic, cdr, t: None,
                                   watched=lambda topic: True)
            gateway.start()
            try:
                while True:
                    time.sleep(0.1)
            finally:
                gateway.close()
        else:
            node = rclpy.create_node("bench_dds_reader")
            for topic, type_name in PER_STEP_TOPICS.items():
                node.create_subscription(message_class(type_name), topic, lambda cdr: None,
                                         BEST_EFFORT_QOS, raw=True)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while True:  # woken per message, and at least every 0.1 s to see a stop signal
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
