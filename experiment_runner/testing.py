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
import hashlib
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rcl_interfaces.srv import (
    GetParameters,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.bag.reader import bag_files
from experiment_runner.processes import (
    DomainLease,
    NodeProcess,
    graph_environment,
    start_node,
    stop_all,
    write_parameters_file,
)
from platform_sim import contract, messages
from platform_sim.dds import use_discovery_profile
from platform_sim.node_main import BackgroundSpin, close_nodes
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
        use_discovery_profile()  # the probe's participant too (platform_sim/dds.py)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.lease.domain_id)
        self.probe = rclpy.create_node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.probe)
        self._spinner = BackgroundSpin(self.executor, self.probe, "test-probe-spin")
        self._spinner.start()
        self.processes: list[NodeProcess] = []
        # SIGINT as a child inherits it: ignored, as in a script's background job; SIG_DFL
        # as from a terminal
        self.child_sigint = signal.SIG_IGN
        self._keep: list[Any] = []

    # -- processes -------------------------------------------------------------------------
    def start(self, name: str, package: str, executable: str,
              parameters: dict[str, Any] | None = None, params_file: Path | None = None,
              arguments: list[str] | None = None) -> NodeProcess:
        """``ros2 run package executable [arguments] --ros-args --params-file ...``:
        ``parameters`` by dotted name, or a ``params_file`` of your own (e.g. a ``ros2 param
        dump``). The child inherits SIGINT as ``child_sigint`` says."""
        if parameters:
            if params_file is not None:
                raise ValueError("give parameters or a params_file, not both")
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

    def parameters(self, node: str, timeout_s: float = 10.0) -> dict[str, Any]:
        """Every parameter of ``node`` (e.g. ``/pdf_controller``) by name, read through its
        list_parameters and get_parameters services as ``ros2 param`` reads them. A parameter
        without a value is an error: a dump would lose it."""
        names = sorted(self.call(f"{node}/list_parameters", ListParameters,
                                 ListParameters.Request(), timeout_s).result.names)
        values = self.call(f"{node}/get_parameters", GetParameters,
                           GetParameters.Request(names=names), timeout_s).values
        if len(values) != len(names):
            raise AssertionError(f"{node}: {len(values)} values for {len(names)} parameters")
        unset = [n for n, v in zip(names, values, strict=True)
                 if v.type == ParameterType.PARAMETER_NOT_SET]
        if unset:
            raise AssertionError(f"{node}: parameters without a value: {unset}")
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}

    def dump_parameters(self, node: str) -> str:
        """What ``ros2 param dump <node>`` prints: the node's base name, ``ros__parameters``,
        dotted names nested, plain ``yaml.dump``. Load it back with ``params_file=``."""
        nested: dict[str, Any] = {}
        for name, value in self.parameters(node).items():
            *groups, leaf = name.split(".")
            where = nested
            for group in groups:
                where = where.setdefault(group, {})
            where[leaf] = list(value) if isinstance(value, (list, tuple)) else value
        return yaml.dump({node.rsplit("/", 1)[-1]: {"ros__parameters": nested}},
                         default_flow_style=False)

    def set_parameters(self, node: str, values: dict[str, Any],
                       atomically: bool = False) -> list[SetParametersResult]:
        """Set parameters of ``node`` ("/platform_sim") through its parameter service, as
        ``ros2 param set`` does: one result per parameter, or one for an atomic set."""
        parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        if atomically:
            return [self.call(f"{node}/set_parameters_atomically", SetParametersAtomically,
                              SetParametersAtomically.Request(parameters=parameters)).result]
        return self.call(f"{node}/set_parameters", SetParameters,
                         SetParameters.Request(parameters=parameters)).results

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
        """Stop the processes, then the probe: its entities destroyed now, after its spin
        thread has stopped (a callback that hangs leaves them, with the context shut down)."""
        stop_all(self.processes)
        if self._spinner.stop():
            close_nodes(self.executor, self.probe, context=self.context)
        else:
            self.context.try_shutdown()
        self.lease.release()


def install_executable(prefix: Path, package: str, executable: str, command: list[str]) -> Path:
    """``command`` as the executable of a package in an ament prefix of its own, laid out as
    colcon installs an ament_python package: with ``prefix`` on AMENT_PREFIX_PATH, ``ros2 run
    package executable`` and the runner's ``--controller external`` find it. Returns ``prefix``.
    """
    (prefix / "share/ament_index/resource_index/packages").mkdir(parents=True, exist_ok=True)
    (prefix / "share/ament_index/resource_index/packages" / package).write_text("")
    lib = prefix / "lib" / package
    lib.mkdir(parents=True, exist_ok=True)
    script = lib / executable
    script.write_text("#!/bin/sh\nexec " + " ".join(shlex.quote(c) for c in command)
                      + ' "$@"\n')
    script.chmod(0o755)
    return prefix


def run_experiment_runner(args: list[str], prefixes: tuple[Path, ...] = (),
                          timeout_s: float = 600.0) -> subprocess.CompletedProcess:
    """``experiment-runner args`` as a user runs it, with ``prefixes`` (e.g. from
    ``install_executable``) on AMENT_PREFIX_PATH; its exit code, stdout and stderr."""
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [*map(str, prefixes), *filter(None, [env.get("AMENT_PREFIX_PATH")])])
    return subprocess.run([str(Path(sys.prefix) / "bin" / "experiment-runner"), *args],
                          env=env, capture_output=True, text=True, timeout=timeout_s)


def latest_status(diagnostics: list, node: str) -> dict[str, Any]:
    """The last /diagnostics status of ``node`` (a name prefix) received: its values by key,
    with ``_message`` and ``_level`` (an int) beside them; {} if none came yet."""
    for d in reversed(diagnostics):
        for s in d.status:
            if s.name.startswith(node):
                level = s.level[0] if isinstance(s.level, bytes) else s.level  # a byte field
                return {kv.key: kv.value for kv in s.values} | {"_message": s.message,
                                                                  "_level": level}
    return {}
def payload_digests(bag: Path, topics: tuple[str, ...]) -> dict[str, str]:
    """A SHA-256 per topic of every message's log time and CDR bytes, in the bag's order: two
    bags with equal digests hold the same messages, byte for byte."""
    digests = {t: hashlib.sha256() for t in topics}
    for path in bag_files(bag):
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
                digests[channel.topic].update(message.log_time.to_bytes(8, "little"))
                digests[channel.topic].update(message.data)
    return {t: d.hexdigest() for t, d in digests.items()}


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
