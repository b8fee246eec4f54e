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
import threading
from collections.abc import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
)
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


class BackgroundSpin:
    """``executor`` spun in a daemon thread until ``stop``, which returns once the thread is
    out of rclpy. Only then may the nodes be destroyed: destroying them, or shutting the
    executor down, under a spinning thread is a known way to crash rclpy (ros2/rclpy#663;
    ``Executor.shutdown`` destroys its guard condition without waiting for the spin), and
    leaving them to the garbage collector destroys them at a random later moment. ``node``
    carries the guard condition that wakes the spin to stop."""

    def __init__(self, executor: Executor, node: Node, name: str) -> None:
        self._executor, self._stopping = executor, False
        self._wake = node.create_guard_condition(lambda: None)
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stopping:
                self._executor.spin_once()
        except (ExternalShutdownException, ShutdownException):
            pass
        except RCLError:  # the context was shut down under the spin
            if self._executor.context.ok():
                raise

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Whether the thread has left the spin (it has never started counts as left)."""
        self._stopping = True
        self._wake.trigger()
        if self._thread.ident is not None:
            self._thread.join(timeout_s)
        return not self._thread.is_alive()
