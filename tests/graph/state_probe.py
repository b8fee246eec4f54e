"""A late observer, as a user writes one: plain rclpy, a node subscribing to /platform/state.

``state_probe.py LAST_STAMP_NS TIMEOUT_S``: prints one JSON line, the stamps it received (each
once) as a count, the first and the last, and whether they are every period from the first,
once it has the state stamped LAST_STAMP_NS or after TIMEOUT_S; exit 0 either way.
"""
import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

PERIOD_NS = 1_000_000


def main() -> int:
    last_ns, timeout_s = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = Node("state_probe")
    stamps: set[int] = set()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, "/platform/state", lambda m: stamps.add(
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), qos)
    deadline = time.monotonic() + timeout_s
    while last_ns not in stamps and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    got = sorted(stamps)
    print(json.dumps({"count": len(got), "first_ns": got[0] if got else None,
                      "last_ns": got[-1] if got else None,
                      "every_period": got == list(range(got[0], got[-1] + 1, PERIOD_NS))
                      if got else False}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
