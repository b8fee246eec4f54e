"""The shutdown idiom of every node of the graph, in one place (Jazzy has no ``with init()``).

SIGINT or SIGTERM ends the node cleanly and quickly (``ros2 run`` and ``ros2 launch`` stop nodes
that way), whatever SIGINT disposition the process inherited, and a second signal cannot cut the
closing short (platform_sim.stopping). The executor is shut down before the node is destroyed
and the context shut down: left to the garbage collector, it would destroy its guard conditions
after the context, and print ``Exception ignored in: Executor.__del__ ... InvalidHandle``. A
callback racing the shutdown may raise RCLError('context is not valid'), which is part of
shutting down, not a failure. A configuration error ends the process with one line naming the
parameter and exit code 2.
"""
import sys
from collections.abc import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from platform_sim.stopping import closing, stop_on_signals


def spin_node(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    stop_on_signals()
    node = executor = None
    try:
        rclpy.init(args=args)
        executor = SingleThreadedExecutor()
        node = factory()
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
        close_nodes(executor, node)
    return 0


def close_nodes(executor: Executor | None, *nodes: Node | None,
                context: rclpy.Context | None = None) -> None:
    """Shut down ``executor``, destroy ``nodes``, shut down the context, in that order and
    whatever was created; no stop signal interrupts it."""
    with closing():
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=context)
