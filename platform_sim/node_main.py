"""The shutdown idiom of every node of the graph, in one place (Jazzy has no ``with init()``).

SIGINT or SIGTERM ends the node cleanly and quickly (``ros2 run`` and ``ros2 launch`` stop nodes
that way), whatever SIGINT disposition the process inherited, and a second signal cannot cut the
closing short (platform_sim.stopping). The executor is shut down before the node is destroyed
and the context shut down: left to the garbage collector, it would destroy its guard conditions
after the context, and print ``Exception ignored in: Executor.__del__ ... InvalidHandle``. A
callback racing the shutdown may raise RCLError('context is not valid'), which is part of
shutting down, not a failure; so is pybind11's RuntimeError out of a message conversion that a
stop signal interrupted. A configuration error ends the process with one line naming the
parameter and exit code 2.
"""
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

from platform_sim.loop_entities import take_all
from platform_sim.stopping import closing, stop_on_signals, stop_requested


def spin_node(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    stop_on_signals()
    node = executor = None
    try:
        rclpy.init(args=args)
        executor = SingleThreadedExecutor()
        node = factory()
        executor.add_node(node)
        per_step = getattr(node, "per_step_subscription", None)
        if per_step is None:
            spin_until_stopped(executor)
        else:
            spin_per_step(executor, [per_step])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
    except (ValueError, ParameterException) as exc:
        print(f"{name}: invalid configuration: {exc}", file=sys.stderr, flush=True)
        return 2
    except RuntimeError:
        # A stop signal's KeyboardInterrupt raised while rclpy converts a message (Python
        # code called from C++) comes out as pybind11's RuntimeError("Unable to convert call
        # argument ..."): that is the stop, not a failure. The spins take signals outside
        # rclpy; this covers what runs before them (the node's construction).
        if not stop_requested():
            raise
    finally:
        close_nodes(executor, node)
    return 0


STOP_POLL_S = 0.1


def spin_until_stopped(executor: Executor) -> None:
    """``executor.spin()`` until a stop signal (taken within STOP_POLL_S, at a wake-up, then
    raised as KeyboardInterrupt) or the context's shutdown.

    Every spin here runs in a ``closing()`` section, so a stop signal never raises
    KeyboardInterrupt inside rclpy's Python code (its executor's wait generator holding every
    entity's handle, a message conversion called from C++): a hazard for its native objects.
    Whether it caused the one crash seen at a stop (malloc(): unaligned tcache chunk, in the
    player) is not known; it was not reproduced."""
    with closing():
        while executor.context.ok() and not stop_requested():
            executor.spin_once(timeout_sec=STOP_POLL_S)


HOUSEKEEPING_S = 0.01
IDLE_HOUSEKEEPING_S = 0.1  # after IDLE_AFTER_S without a message: an idle node costs ~1 %
IDLE_AFTER_S = 1.0
SHORTEST_PASS_INTERVAL_S = 1e-3  # a timer due sooner waits for the pass after


def spin_per_step(executor: Executor, subscriptions: Sequence[Subscription],
                  until: Callable[[], bool] = lambda: False,
                  housekeeping_s: float = HOUSEKEEPING_S) -> None:
    """Serve ``subscriptions`` (in loop_entities.ServedOutsideExecutors) from a wait on them
    alone, and the executor's nodes' other entities (parameters, services, timers, /clock) in
    a pass every ``housekeeping_s`` while messages arrive, every IDLE_HOUSEKEEPING_S once
    none has for IDLE_AFTER_S, and whenever one of their timers is due; all in this thread,
    until ``until()`` (checked after every wake-up), a stop signal (as in
    ``spin_until_stopped``: KeyboardInterrupt once out of rclpy) or the context's shutdown
    (ExternalShutdownException).

    rclpy's executor rebuilds its wait set over every entity of its nodes in Python at each
    wake-up; for a node answering one message a step that was most of its CPU (a ping-pong's
    pong: 1070 us a step against 465-525 this way, 0.63-0.78 of the round trip). The wait set
    is rclpy's own low-level one (its executors use it; rclpy 7.1 has no public one).
    """
    context = executor.context
    wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, context.handle)
    handles = [subscription.handle for subscription in subscriptions]
    last_message = time.monotonic()
    next_pass = last_message + housekeeping_s
    with closing():
        while not until() and not stop_requested():
            if not context.ok():
                raise ExternalShutdownException()
            with ExitStack() as in_use:
                wait_set.clear_entities()
                for handle in handles:
                    in_use.enter_context(handle)
                    wait_set.add_subscription(handle)
                wait_set.wait(max(0, round((next_pass - time.monotonic()) * 1e9)))
                ready = wait_set.get_ready_entities("subscription")
            for subscription, handle in zip(subscriptions, handles, strict=True):
                if handle.pointer in ready:
                    for message in take_all(subscription):
                        subscription.callback(message)
                    last_message = time.monotonic()
            now = time.monotonic()
            if now >= next_pass:
                _serve_ready(executor)
                idle = now - last_message > IDLE_AFTER_S
                next_pass = now + max(SHORTEST_PASS_INTERVAL_S,
                                      min(IDLE_HOUSEKEEPING_S if idle else housekeeping_s,
                                          _next_timer_s(executor)))


def _next_timer_s(executor: Executor) -> float:
    """Seconds until the next timer of the executor's nodes is due (inf if none is)."""
    due_ns = [due for node in executor.get_nodes() for timer in node.timers
              if (due := timer.time_until_next_call()) is not None]
    return min(due_ns) * 1e-9 if due_ns else math.inf


def _serve_ready(executor: Executor) -> None:
    """Every callback the executor has ready now, as ``spin_once`` runs them, then return."""
    while True:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0)
        except TimeoutException:
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()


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
