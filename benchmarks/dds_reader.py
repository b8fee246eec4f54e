"""The standalone Foxglove bridge's ROS side alone, as a counter-experiment for (g).

``python -m benchmarks.dds_reader``: the bridge's own GraphGateway, watched on every per-step
topic (so reading them best effort, taken every 20 ms), with a relay that drops everything,
at the bridge's idle CPU priority, until SIGINT: no WebSocket server, no client. What it costs
the loop is what one more DDS reader of the per-step topics costs.
"""
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from experiment_runner.foxglove_bridge import PER_STEP_TOPICS, GraphGateway, lower_cpu_priority
from platform_sim.stopping import stop_on_signals


def main() -> int:
    print(f"dds_reader: CPU priority {lower_cpu_priority()}", file=sys.stderr, flush=True)
    stop_on_signals()  # SIGINT raises KeyboardInterrupt here, not in rclpy's signal thread
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        gateway = GraphGateway(rclpy.get_default_context(), PER_STEP_TOPICS,
                               lambda topic, cdr, t: None, watched=lambda topic: True)
        gateway.start()
        try:
            while True:
                time.sleep(0.1)
        finally:
            gateway.close()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
