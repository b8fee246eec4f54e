"""The shutdown idiom of every node of the graph, in one place (Jazzy has no ``with init()``).

SIGINT ends the node cleanly and quickly (``ros2 run`` and ``ros2 launch`` stop nodes that way);
a callback racing the shutdown may raise RCLError('context is not valid'), which is part of
shutting down, not a failure. A configuration error ends the process with one line naming the
parameter and exit code 2.
"""
import sys
from collections.abc import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def spin_node(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
    except (ValueError, ParameterException) as exc:
        print(f"{name}: invalid configuration: {exc}", file=sys.stderr, flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
