"""A pytest harness for topic-level tests against the real nodes (installed as a pytest plugin).

The ``ros_graph`` fixture leases a private ROS domain with localhost-only discovery, starts the
executables you ask for as separate processes (resolved as ``ros2 run`` does) with SIGINT
ignored, as a job started in the background by a script inherits it (each executable must stop
on SIGINT all the same), hands you a probe node spinning in the test process, and stops every
process by PID when the test ends::

    def test_plant_moves(ros_graph):
        states = ros_graph.subscribe(contract.STATE_TOPIC, JointState)
        ros_graph.start_plant(fidelity="analytical")
        ros_graph.act_as_controller(lambda m: np.array([5.0, 5.0]))
        ros_graph.wait_for(lambda: len(states) > 100, 20, "100 states")

Messages a node publishes before the probe matched are lost (DDS); the plant re-sends its first
state until it is answered, so a lockstep graph still starts whatever the order.
"""
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.processes import (
    DomainLease,
    NodeProcess,
    graph_environment,
    start_node,
    stop_all,
    write_parameters_file,
)
from platform_sim import contract, messages
from servo_controller.reference import SampledTrajectory
from servo_controller.registry import CONTROLLERS
from servo_controller.trajectory_layout import trajectory_cdr

CONTROL_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class GraphHarness:
    """Processes of one test graph, and a probe node to talk to them."""

    def __init__(self, work_dir: Path) -> None:
        self.work_dir = work_dir
        self.lease = DomainLease()
        self.env = graph_environment(self.lease.domain_id)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.lease.domain_id)
        self.probe = rclpy.create_node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.probe)
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()
        self.processes: list[NodeProcess] = []
        # SIGINT as a child inherits it: ignored, as in a script's background job; SIG_DFL
        # as from a terminal
        self.child_sigint = signal.SIG_IGN
        self._keep: list[Any] = []

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context was shut down under it: the test is over
            pass

    # -- processes -------------------------------------------------------------------------
    def start(self, name: str, package: str, executable: str,
              parameters: dict[str, Any] | None = None,
              arguments: list[str] | None = None) -> NodeProcess:
        params_file = None
        if parameters:
            params_file = write_parameters_file(self.work_dir / f"{name}.params.yaml",
                                                parameters)
        process = start_node(name, package, executable, self.env, self.work_dir / "logs",
                             params_file, arguments, self.child_sigint)
        self.processes.append(process)
        return process

    def start_plant(self, **parameters: Any) -> NodeProcess:
        """The plant node; parameters by their dotted names, e.g. ``**{"loop.max_steps": 50}``."""
        return self.start("platform_sim", "platform_sim", "plant", parameters)

    def start_controller(self, controller: str = "pdf", **parameters: Any) -> NodeProcess:
        spec = CONTROLLERS[controller]
        return self.start(controller, spec.package, spec.executable, parameters)

    # -- the probe -------------------------------------------------------------------------
    def subscribe(self, topic: str, msg_type: type, qos: QoSProfile = CONTROL_QOS,
                  raw: bool = False) -> list:
        """A list that fills with every message received on ``topic``."""
        received: list = []
        self._keep.append(self.probe.create_subscription(msg_type, topic, received.append, qos,
                                                         raw=raw))
        return received

    def publisher(self, topic: str, msg_type: type, qos: QoSProfile = CONTROL_QOS):
        return self.probe.create_publisher(msg_type, topic, qos)

    def publish_trajectory(self, trajectory: SampledTrajectory) -> None:
        pub = self.publisher(contract.TRAJECTORY_TOPIC, JointTrajectory, LATCHED_QOS)
        pub.publish(trajectory_cdr(trajectory))
        self._keep.append(pub)

    def act_as_controller(self, policy: Callable[[contract.PlatformMeasurement], np.ndarray]):
        """Answer every state with ``policy(measurement)`` (repeats get the same answer)."""
        pub = self.publisher(contract.COMMAND_TOPIC, JointState)
        answered: dict[int, bytes] = {}

        def on_state(cdr: bytes) -> None:
            m = messages.decode_state(cdr)
            if m.time_ns not in answered:
                answered[m.time_ns] = messages.encode_command(m.time_ns, policy(m))
            pub.publish(answered[m.time_ns])
        self._keep += [pub, self.probe.create_subscription(JointState, contract.STATE_TOPIC,
                                                           on_state, CONTROL_QOS, raw=True)]

    def call(self, service: str, srv_type: type, request: Any, timeout_s: float = 10.0) -> Any:
        client = self.probe.create_client(srv_type, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise AssertionError(f"service {service} did not appear within {timeout_s} s")
        future = client.call_async(request)
        self.wait_for(future.done, timeout_s, f"a reply from {service}")
        return future.result()

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait on a condition with a deadline (never a bare sleep); fail naming it."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            for p in self.processes:
                if p.exit_code() is not None and p.exit_code() != 0:
                    raise AssertionError(f"{p.name} exited ({p.exit_code()}) while waiting for "
                                         f"{what}: {p.log_tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            time.sleep(0.01)

    def close(self) -> None:
        stop_all(self.processes)
        self.context.try_shutdown()
        self._spinner.join(5)
        self.lease.release()


def pids_mentioning(text: str) -> list[int]:
    """PIDs of the processes whose command line mentions ``text``: with a test's tmp_path,
    what is still running of the graph it started (the params files live there)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in (entry / "cmdline").read_bytes().decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.fixture
def ros_graph(tmp_path: Path) -> Iterator[GraphHarness]:
    """A private ROS graph for one test; everything it started is stopped afterwards."""
    harness = GraphHarness(tmp_path)
    try:
        yield harness
    finally:
        harness.close()
