"""``foxglove-bridge`` (``ros2 run experiment_runner foxglove_bridge``): the graph in Foxglove.

Examples::

    foxglove-bridge                                   # ws://127.0.0.1:8765, the contract's topics
    foxglove-bridge --port 8766 --topics /tf /rosout  # and other topics of standard types
    experiment-runner --controller pdf --foxglove 8765 --output results/try   # in the runner
    bag-player results/bags/cyclic_pdf --foxglove 8765 --rate 0.1             # a replay

A Foxglove WebSocket server (on the Foxglove SDK; it accepts the subprotocol by either name,
foxglove.sdk.v1 or foxglove.websocket.v1, experiment_runner.foxglove_gate) with one channel per
topic: the topic's ros2msg schema, the same text our bags carry (experiment_runner.bag.schemas),
and ``cdr`` encoding; every message is relayed as the CDR bytes that crossed DDS, with the log
time a bag of this project gives it (the stamp it starts with: a step's simulated time), in
batches sent at least every 20 ms (``SEND_BATCH``). The server keeps at most ``--backlog``
messages per client and drops the oldest when a client does not read, so a slow or stalled
client never holds the loop up. The standalone bridge reads the per-step topics best effort,
taking what its keep-last queues hold every 20 ms: a DDS writer never waits for a best effort
reader, so the bridge cannot back-pressure the lockstep loop either, and it reads them only
while a client watches; it runs at the idle CPU priority (``--cpu-priority``), so it cannot
take a core from the loop either. In the runner, the bridge takes the per-step bytes from the
plant's tap (no DDS reader at all), as the recorder does.

Live tuning: the protocol's parameters capability lists, gets and sets the ROS parameters of
every node of the graph that serves them, named ``/<node>.<parameter>`` (``/pdf_controller.pk1v``),
through the nodes' own parameter services: their range checks and validation apply, and a
refusal comes back to the client as an error status naming the parameter and the reason (the
value it then shows is the node's, unchanged). The services capability calls
/platform/servo_on, /platform/emergency_stop and /platform/reset_alarm. Every change a node
accepts is on /parameter_events, which the runner records. Control is offered on a loopback
address only (the runner's and the player's bridges listen on 127.0.0.1); on any other
``--host`` the bridge is view only unless ``--allow-control`` is given, and its start-up line
says which. ``--certfile``/``--keyfile``: wss:// (TLS). Clients and layouts: docs/foxglove.md.
"""
import argparse
import collections
import contextlib
import ipaddress
import os
import socket
import ssl
import sys
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass

import foxglove
import rclpy
from foxglove.websocket import Capability
from rcl_interfaces.msg import ParameterEvent
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args

from experiment_runner.bag.reader import CONFIGURATION_TOPIC
from experiment_runner.bag.schemas import SCHEMA_ENCODING, interface_file, message_definition
from experiment_runner.foxglove_gate import SubprotocolGate, tls_context
from experiment_runner.player_node import message_class
from experiment_runner.processes import GraphError
from experiment_runner.recorder import PARAMETER_EVENTS_TOPIC, leading_stamp_ns
from experiment_runner.recorder import type_name as ros_type_name
from platform_sim import contract
from platform_sim.loop_entities import take_all
from platform_sim.node_main import BackgroundSpin
from platform_sim.stopping import closing, stop_on_signals

PER_STEP_TOPICS = {contract.CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
                   contract.STATE_TOPIC: "sensor_msgs/msg/JointState",
                   contract.COMMAND_TOPIC: "sensor_msgs/msg/JointState"}
LATCHED_TOPICS = {contract.TRAJECTORY_TOPIC: "trajectory_msgs/msg/JointTrajectory",
                  CONFIGURATION_TOPIC: "std_msgs/msg/String"}
EVENT_TOPICS = {contract.DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
                PARAMETER_EVENTS_TOPIC: "rcl_interfaces/msg/ParameterEvent"}
CONTRACT_TOPICS = {**PER_STEP_TOPICS, **LATCHED_TOPICS, **EVENT_TOPICS}
SERVICES = {"/platform/servo_on": "std_srvs/srv/SetBool",
            "/platform/emergency_stop": "std_srvs/srv/Trigger",
            "/platform/reset_alarm": "std_srvs/srv/Trigger"}
DEFAULT_BACKLOG = 256  # messages per client (a quarter of a second of steps)
# Messages are handed to the server in batches, from a thread of their own: the server's threads
# and a client each wake once per batch instead of once per message (measured with one client:
# 19 instead of 54 us of the server's CPU per step, 76 instead of 184 of the client's), and a
# live view cannot tell 20 ms.
SEND_BATCH = 64  # messages (a quarter of the backlog)
SEND_INTERVAL_S = 0.02  # the longest a message waits for its batch
REQUEST_TIMEOUT_S = 5.0
SEND_GRACE_S = 0.5
# A best-effort reader is never waited for by a writer. The standalone bridge takes the per-step
# messages every SEND_INTERVAL_S instead of waking per message (rclpy's executor costs tens of
# microseconds a wake-up); the queue holds what arrives in between, with a margin.
BEST_EFFORT_QOS = QoSProfile(depth=DEFAULT_BACKLOG, reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

Relay = Callable[[str, bytes, int], None]  # (topic, CDR bytes, log time in ns)


def _ros2msg(name: str, text: str) -> foxglove.Schema:
    return foxglove.Schema(name=name, encoding=SCHEMA_ENCODING, data=text.encode())


def service_schema(type_name: str) -> foxglove.ServiceSchema:
    """A service's request and response as ros2msg schemas, cut from its installed .srv file
    (the three platform services have primitive fields only)."""
    text = "\n" + interface_file(type_name, ".srv").read_text()
    request, response = (part.lstrip("\n") for part in text.split("\n---\n"))
    return foxglove.ServiceSchema(
        name=type_name,
        request=foxglove.MessageSchema(encoding="cdr",
                                       schema=_ros2msg(f"{type_name}_Request", request)),
        response=foxglove.MessageSchema(encoding="cdr",
                                        schema=_ros2msg(f"{type_name}_Response", response)))


_STAMPS = ("std_msgs/Header", "Header", "builtin_interfaces/Time")


def log_time_function(topic: str, type_name: str) -> Callable[[bytes], int]:
    """How to give a message the log time a bag of this project gives it: 0 for the latched
    topics, else the stamp it starts with (a step's simulated time for the per-step topics);
    a message of a type without a leading stamp gets the wall time it arrived."""
    if topic in LATCHED_TOPICS:
        return lambda cdr: 0
    fields = (line.split("#")[0].split() for line in message_definition(type_name).splitlines())
    first = next((f[0] for f in fields if f and "=" not in "".join(f)), None)  # not a constant
    if first in _STAMPS:
        return leading_stamp_ns
    return lambda cdr: time.time_ns()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on right now (for tests and benchmarks)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _relaying(relay: Relay, topic: str, type_name: str) -> Callable[[bytes], None]:
    log_time = log_time_function(topic, type_name)
    return lambda cdr: relay(topic, cdr, log_time(cdr))


@dataclass
class _PerStepTopic:
    """A per-step topic the standalone bridge relays, and its DDS reader while watched."""

    topic: str
    msg_type: type
    log_time: Callable[[bytes], int]
    subscription: Subscription | None = None


class GraphGateway:
    """The bridge's ROS side: its own node, spun in a thread of its own, with raw subscriptions
    to the topics it relays, parameter clients of the graph's nodes and the platform services.
    The SDK calls its request handlers on its own threads; they wait for the ROS answers."""

    def __init__(self, context: rclpy.Context, subscriptions: dict[str, str],
                 relay: Relay, watched: Callable[[str], bool]) -> None:
        """``watched(topic)``: whether a client is subscribed to that topic's channel."""
        self.node = rclpy.create_node("foxglove_bridge", context=context,
                                      start_parameter_services=False)
        # The per-step topics on a node no executor spins: taken in batches (``_take_per_step``).
        # Only the standalone bridge has one; in the runner they come from the plant's tap.
        self._per_step_node = (rclpy.create_node("foxglove_bridge_per_step", context=context,
                                                 start_parameter_services=False)
                               if PER_STEP_TOPICS.keys() & subscriptions.keys() else None)
        self._relay, self._watched = relay, watched
        self._per_step: list[_PerStepTopic] = []
        for topic, type_name in subscriptions.items():
            if topic in PER_STEP_TOPICS:
                self._per_step.append(_PerStepTopic(topic, message_class(type_name),
                                                    log_time_function(topic, type_name)))
                continue
            qos = LATCHED_QOS if topic in LATCHED_TOPICS else EVENT_QOS
            self.node.create_subscription(message_class(type_name), topic,
                                          _relaying(relay, topic, type_name), qos, raw=True)
        if self._per_step:
            self.node.create_timer(SEND_INTERVAL_S, self._take_per_step,
                                   clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._clients = {name: self.node.create_client(message_class(type_name), name)
                         for name, type_name in SERVICES.items()}
        self._parameter_clients: dict[str, AsyncParameterClient] = {}
        self._lock = threading.Lock()
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._spinner = BackgroundSpin(self._executor, self.node, "foxglove-ros-spin")

    def start(self) -> None:
        self._spinner.start()

    def close(self) -> None:
        """The nodes destroyed once their spin has stopped; a callback that hangs leaves them
        to the context's shutdown (destroying them under it could crash the process)."""
        if not self._spinner.stop():
            print("foxglove bridge: its ROS thread did not stop within 5 s; its nodes are left "
                  "to the context's shutdown", file=sys.stderr, flush=True)
            return
        self._executor.shutdown()
        self.node.destroy_node()
        if self._per_step_node is not None:
            self._per_step_node.destroy_node()

    def _take_per_step(self) -> None:
        """Relay what the per-step subscriptions hold, in log-time order (a step's /clock,
        state and command in that order, as in a bag).

        A per-step topic has its DDS reader only while a client watches its channel (as
        foxglove_bridge does): every reader costs each of the loop's writes, and an idle
        bridge would cost the loop as much as a watched one (``benchmarks.dds_reader``)."""
        taken = []
        for rank, relayed in enumerate(self._per_step):
            watched = self._watched(relayed.topic)
            if watched and relayed.subscription is None:
                relayed.subscription = self._per_step_node.create_subscription(
                    relayed.msg_type, relayed.topic, lambda cdr: None, BEST_EFFORT_QOS,
                    raw=True)
            elif not watched and relayed.subscription is not None:
                self._per_step_node.destroy_subscription(relayed.subscription)
                relayed.subscription = None
            if relayed.subscription is not None:
                taken += [(relayed.log_time(cdr), rank, relayed.topic, cdr)
                          for cdr in take_all(relayed.subscription)]
        taken.sort(key=lambda item: item[:2])
        for log_time_ns, _, topic, cdr in taken:
            self._relay(topic, cdr, log_time_ns)

    def _wait(self, future, what: str):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(REQUEST_TIMEOUT_S):
            raise TimeoutError(f"{what}: no answer within {REQUEST_TIMEOUT_S:g} s")
        return future.result()

    # -- services --------------------------------------------------------------------------
    def call_service(self, name: str, request_cdr: bytes) -> bytes:
        client = self._clients[name]
        if not client.service_is_ready():
            raise RuntimeError(f"{name}: service not available")
        srv_type = message_class(SERVICES[name])
        request = deserialize_message(request_cdr, srv_type.Request)
        return serialize_message(self._wait(client.call_async(request), name))

    # -- parameters ------------------------------------------------------------------------
    def parameter_nodes(self) -> list[str]:
        """Fully qualified names of the nodes that serve their parameters, this one excepted."""
        services = {name for name, _ in self.node.get_service_names_and_types()}
        return sorted(full for name, namespace in self.node.get_node_names_and_namespaces()
                      if (full := f"{namespace.rstrip('/')}/{name}") != "/foxglove_bridge"
                      and f"{full}/list_parameters" in services)

    def _client(self, node: str) -> AsyncParameterClient:
        with self._lock:
            if node not in self._parameter_clients:
                self._parameter_clients[node] = AsyncParameterClient(self.node, node)
            client = self._parameter_clients[node]
        if not client.wait_for_services(REQUEST_TIMEOUT_S):
            raise TimeoutError(f"{node}: parameter services not available")
        return client

    def get(self, node: str, names: list[str] | None = None) -> dict[str, object]:
        """{name: value} of the node's parameters (all of them without ``names``)."""
        client = self._client(node)
        if names is None:
            names = list(self._wait(client.list_parameters(), f"{node} list").result.names)
        values = self._wait(client.get_parameters(names), f"{node} get").values
        if len(values) != len(names):  # rclpy answers nothing if one of them is not declared
            if len(names) == 1:
                raise ValueError(f"{node}: no parameter {names[0]}")
            found = {}
            for name in names:
                with contextlib.suppress(ValueError):
                    found.update(self.get(node, [name]))
            return found
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}

    def set(self, node: str, values: dict[str, object]) -> dict[str, str]:
        """Set parameters on ``node`` as their current types; {name: reason} of the refused."""
        current = self.get(node, list(values))
        parameters = [_typed_parameter(n, current[n], v) for n, v in values.items()]
        results = self._wait(self._client(node).set_parameters(parameters), f"{node} set")
        return {p.name: r.reason or "refused" for p, r in zip(parameters, results.results,
                                                              strict=True)
                if not r.successful}


def _typed_parameter(name: str, current: object, value: object) -> Parameter:
    """``value`` as a ROS parameter of the current value's type (JSON has one number type)."""
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    elif isinstance(current, list) and current and isinstance(current[0], float):
        value = [float(v) for v in value]
    return Parameter(name, value=value)


def foxglove_parameter(name: str, value: object) -> foxglove.Parameter:
    """A ROS value as a Foxglove parameter, floats kept floats (1600.0 is not 1600)."""
    if isinstance(value, float):
        return foxglove.Parameter(name, value=value, type=foxglove.ParameterType.Float64)
    if isinstance(value, list) and value and isinstance(value[0], float):
        return foxglove.Parameter(name, value=value, type=foxglove.ParameterType.Float64Array)
    return foxglove.Parameter(name, value=list(value) if isinstance(value, tuple) else value)


def split_parameter_name(full: str) -> tuple[str, str]:
    """('/pdf_controller', 'design_model.mass_kg') from '/pdf_controller.design_model.mass_kg'
    (node names have no dots)."""
    node, dot, name = full.partition(".")
    if not (node.startswith("/") and dot and name):
        raise ValueError(f"{full!r}: expected /<node>.<parameter>")
    return node, name


class _Listener(foxglove.websocket.ServerListener):
    """A subscription to a latched channel, answered with its last message; the protocol's
    parameter requests, answered through the gateway (offered only with control)."""

    def __init__(self, bridge: "FoxgloveBridge") -> None:
        self.bridge = bridge

    def on_subscribe(self, client, channel):
        self.bridge.deliver_latched(channel.topic)

    def on_get_parameters(self, client, param_names, request_id=None):
        gateway = self.bridge.gateway
        by_node: dict[str, list[str] | None] = {}
        try:
            if not param_names:
                by_node = dict.fromkeys(gateway.parameter_nodes())
            for full in param_names:
                node, name = split_parameter_name(full)
                by_node.setdefault(node, []).append(name)
        except ValueError as exc:
            self.bridge.report(f"get parameters: {exc}")
        answered = []
        for node, names in by_node.items():
            try:
                answered += [foxglove_parameter(f"{node}.{n}", v)
                             for n, v in gateway.get(node, names).items()]
            except (ValueError, TimeoutError) as exc:
                self.bridge.report(f"get parameters: {exc}")
        return answered

    def on_set_parameters(self, client, parameters, request_id=None):
        gateway = self.bridge.gateway
        answered = []
        for parameter in parameters:
            try:
                node, name = split_parameter_name(parameter.name)
                refused = gateway.set(node, {name: parameter.get_value()})
                if refused:
                    self.bridge.report(f"{parameter.name} refused: {refused[name]}")
                value = gateway.get(node, [name])[name]
            except (ValueError, TypeError, TimeoutError) as exc:
                self.bridge.report(f"{parameter.name} not set: {exc}")
                continue
            answered.append(foxglove_parameter(parameter.name, value))
        return answered


class FoxgloveBridge:
    """The WebSocket server, its channels, and (with ``context``) the graph's parameters and
    services. ``relay`` is safe to call from any thread; it never blocks on a client."""

    def __init__(self, topics: dict[str, str], port: int, host: str = "127.0.0.1",
                 context: rclpy.Context | None = None,
                 subscriptions: dict[str, str] | None = None,
                 backlog: int = DEFAULT_BACKLOG,
                 ssl_context: ssl.SSLContext | None = None,
                 latched: Collection[str] | None = None, allow_control: bool = True) -> None:
        """``latched``: the transient-local topics (default: those of LATCHED_TOPICS relayed),
        whose last message a client gets when it subscribes (``deliver_latched``).
        ``allow_control`` False: view only, the graph's parameters and services are not offered
        (the SDK refuses a client's requests for them), whatever ``context``."""
        self.sdk_context = foxglove.Context()
        self._latched = set(LATCHED_TOPICS if latched is None else latched) & set(topics)
        self._last: dict[str, tuple[bytes, int]] = {}  # latched topic -> (CDR, log time)
        self._calls, self._calls_in_flight = threading.Condition(), 0
        self._log, self._channels = {}, {}
        for topic, type_name in topics.items():
            channel = foxglove.Channel(topic, message_encoding="cdr",
                                       schema=_ros2msg(type_name, message_definition(type_name)),
                                       context=self.sdk_context)
            self._log[topic], self._channels[topic] = channel.base.log, channel
        self.gateway = None
        options = {"server_listener": _Listener(self)}
        self.control = context is not None and allow_control
        if context is not None:
            self.gateway = GraphGateway(context, subscriptions or {}, self._from_graph,
                                        lambda topic: self._channels[topic].has_sinks())
        if self.control:
            options |= {"capabilities": [Capability.Parameters, Capability.Services],
                        "services": [foxglove.Service(name, schema=service_schema(type_name),
                                                      handler=self._service_handler(name))
                                     for name, type_name in SERVICES.items()]}
        # The SDK's server on an ephemeral loopback port, behind the gate on the public one
        # (experiment_runner.foxglove_gate: both subprotocol names, TLS).
        self.server = foxglove.start_server(
            name="servo-emulator" if self.control or context is None else VIEW_ONLY_NAME,
            host="127.0.0.1", port=0, supported_encodings=["cdr"],
            context=self.sdk_context, message_backlog_size=backlog, **options)
        try:
            self.gate = SubprotocolGate(host, port, self.server.port, ssl_context)
        except RuntimeError:
            self.server.stop()
            raise
        self._reports = 0
        self._outbox: collections.deque = collections.deque()  # (log, CDR bytes, log time)
        self._batch_ready, self._closing = threading.Event(), False
        self._sender = threading.Thread(target=self._send_batches, name="foxglove-sender",
                                        daemon=True)
        self._sender.start()
        if self.gateway is not None:
            self.gateway.start()

    def _from_graph(self, topic: str, cdr: bytes, log_time_ns: int) -> None:
        """A message the gateway received: relayed, and a parameter event also pushed to the
        clients watching those parameters (a change made with ``ros2 param set`` included)."""
        self.relay(topic, cdr, log_time_ns)
        if topic == PARAMETER_EVENTS_TOPIC and self.control:
            event = deserialize_message(cdr, ParameterEvent)
            values = [foxglove_parameter(f"{event.node}.{p.name}",
                                         parameter_value_to_python(p.value))
                      for p in (*event.new_parameters, *event.changed_parameters)]
            if values:
                self.server.publish_parameter_values(values)

    def relay(self, topic: str, cdr: bytes, log_time_ns: int) -> None:
        """Queue one message for the clients (sent within SEND_INTERVAL_S, in order)."""
        log = self._log.get(topic)
        if log is not None:
            if topic in self._latched:
                self._last[topic] = (cdr, log_time_ns)
            self._outbox.append((log, cdr, log_time_ns))
            if len(self._outbox) >= SEND_BATCH:
                self._batch_ready.set()

    def deliver_latched(self, topic: str) -> None:
        """A latched topic's last message, sent again at once: what a transient-local reader
        joining late gets from DDS (one that subscribes before the first message gets it as
        it is relayed). foxglove-sdk 0.30's Python API does not say which of its sinks a client
        is (``Client.id`` is not the sink id ``Channel.log`` takes), so the message goes to
        every client subscribed to the channel: one that was already gets it once more, the
        same bytes with the same log time."""
        last = self._last.get(topic)
        if last is not None:
            self._log[topic](*last)

    def _send_batches(self) -> None:
        while not self._closing:
            self._batch_ready.wait(SEND_INTERVAL_S)
            self._batch_ready.clear()
            self._send_queued()

    def _send_queued(self) -> None:
        outbox = self._outbox
        while outbox:
            log, cdr, log_time_ns = outbox.popleft()
            log(cdr, log_time_ns)

    def tee(self, tap: Callable[[str, bytes, int], None]) -> Callable[[str, bytes, int], None]:
        """A plant tap that feeds ``tap`` (the recorder) and then this bridge."""
        relay = self.relay

        def both(topic: str, cdr: bytes, stamp_ns: int) -> None:
            tap(topic, cdr, stamp_ns)
            relay(topic, cdr, stamp_ns)
        return both

    def report(self, text: str) -> None:
        """An error status to every client (Foxglove shows it in its problems list)."""
        self._reports += 1
        self.server.publish_status(text, foxglove.StatusLevel.Error, f"bridge-{self._reports}")

    def _service_handler(self, name: str):
        def handle(request: foxglove.ServiceRequest) -> bytes:
            with self._calls:
                self._calls_in_flight += 1
            try:
                return self.gateway.call_service(name, request.payload)
            finally:
                with self._calls:
                    self._calls_in_flight -= 1
                    self._calls.notify_all()
        return handle

    @property
    def port(self) -> int:
        return self.gate.port

    def close(self) -> None:
        """Once the service calls under way are answered and the server had SEND_GRACE_S to
        send what it was handed last (it sends after a handler returns, and from its clients'
        queues; stopping drops what is not sent): an emergency stop ends a runner's run, and its
        caller should hear it worked; a replay's client should get its last messages."""
        with self._calls:
            self._calls.wait_for(lambda: self._calls_in_flight == 0, REQUEST_TIMEOUT_S)
        self._closing = True
        self._batch_ready.set()
        self._sender.join()
        self._send_queued()
        time.sleep(SEND_GRACE_S)
        self.gate.close()
        self.server.stop()
        if self.gateway is not None:
            self.gateway.close()


class _NoBridge:
    """What a run without ``--foxglove`` gets: the tap unchanged, nothing to close."""

    def tee(self, tap):
        return tap

    def close(self) -> None:
        pass


def in_process(port: int | None, context: rclpy.Context):
    """The bridge of a process hosting the plant (the runner): per-step topics from the plant's
    tap (``bridge.tee(recorder.record_step)``), the others from DDS, parameters and services
    of the graph. None: no bridge."""
    if port is None:
        return _NoBridge()
    others = {t: n for t, n in CONTRACT_TOPICS.items() if t not in PER_STEP_TOPICS}
    try:
        bridge = FoxgloveBridge(CONTRACT_TOPICS, port, context=context, subscriptions=others)
    except RuntimeError as exc:  # the port is taken
        raise GraphError(f"foxglove bridge on port {port}: {exc}") from None
    print(f"foxglove bridge: ws://127.0.0.1:{bridge.port}", file=sys.stderr, flush=True)
    return bridge


def for_player(player, port: int) -> FoxgloveBridge:
    """The bridge of a bag player: its topics as the bag types them, fed as it publishes."""
    topics = {topic: ros_type_name(publisher.msg_type)
              for topic, publisher in player.publishers_by_topic.items()}
    if player.clock_publisher is not None:
        topics[contract.CLOCK_TOPIC] = PER_STEP_TOPICS[contract.CLOCK_TOPIC]
    latched = {topic for topic, publisher in player.publishers_by_topic.items()
               if publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL}
    latched |= LATCHED_TOPICS.keys()  # as the runner relays them, whatever the bag recorded
    bridge = FoxgloveBridge(topics, port, latched=latched)
    player.tap = bridge.relay
    print(f"foxglove bridge: ws://127.0.0.1:{bridge.port}", file=sys.stderr, flush=True)
    return bridge


VIEW_ONLY_NAME = ("servo-emulator (view only: parameters and services need the bridge on the"
                  " loopback address, or --allow-control)")


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback one (0.0.0.0, '' and :: are every
    interface; a name is resolved). A name that does not resolve: ValueError."""
    if host in ("", "0.0.0.0", "::"):
        return False
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except socket.gaierror as exc:
        raise ValueError(f"--host {host}: {exc.strerror}") from None
    return all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addresses)


def control_decision(host: str, allow_control: bool) -> tuple[bool, str]:
    """Whether the bridge on ``host`` offers the graph's parameters and services, and the
    start-up line's words for it."""
    if is_loopback(host):
        return True, "control (parameters, services) on the loopback address"
    if allow_control:
        return True, (f"control (parameters, services) on {host}: --allow-control, anyone who "
                      "reaches this port can change gains and stop the platform")
    return False, (f"view only: parameters and services are not offered on {host} "
                   "(--allow-control to offer them there)")


CPU_PRIORITIES = ("idle", "normal")


def lower_cpu_priority() -> str:
    """Run every thread of this process, and so every thread started later (DDS's, the
    server's, ours), at Linux's SCHED_IDLE: on CPU time no other process wants. Call it before
    rclpy.init.

    The bridge observes a latency-bound loop: at the normal priority, a thread of the bridge
    woken by a message can take the core the plant or the controller is about to wake on
    (``make bench``'s row (g), standalone pairs). Returns the priority it runs at, and why,
    for the start-up line.
    """
    try:
        idle = os.SCHED_IDLE, os.sched_param(0)
        for thread in os.listdir("/proc/self/task"):  # this one, and those imports started (BLAS)
            with contextlib.suppress(ProcessLookupError):  # one that has ended
                os.sched_setscheduler(int(thread), *idle)
        return "idle (SCHED_IDLE)"
    except (AttributeError, OSError) as exc:  # not Linux, or a sandbox that refuses it
        return f"normal (SCHED_IDLE not available: {exc})"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="foxglove-bridge", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default: local); on any other than a loopback "
                        "address the bridge is view only unless --allow-control is given")
    p.add_argument("--allow-control", action="store_true",
                   help="offer the graph's parameters and services (gains, e-stop, servo on, "
                        "reset) on a non-loopback --host too")
    p.add_argument("--certfile", help="PEM certificate: serve wss:// (TLS), with --keyfile")
    p.add_argument("--keyfile", help="PEM private key of --certfile")
    p.add_argument("--topics", nargs="+", default=[],
                   help="other topics to relay (standard types, found on the graph)")
    p.add_argument("--backlog", type=int, default=DEFAULT_BACKLOG,
                   help="messages kept per client before the oldest are dropped")
    p.add_argument("--cpu-priority", choices=CPU_PRIORITIES, default="idle",
                   help="idle (default): the bridge runs on CPU time the graph leaves over, so "
                        "that it takes no core from the loop (on a fully loaded host the view "
                        "stalls instead, and so do the answers to Foxglove's requests and its "
                        "own stop); "
                        "normal: as any process")
    return p


def _other_topics(node, wanted: list[str]) -> dict[str, str]:
    found = dict(node.get_topic_names_and_types())
    missing = [t for t in wanted if t not in found]
    if missing:
        raise ValueError(f"not on the graph (yet): {', '.join(missing)}")
    return {t: found[t][0] for t in wanted}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else ["foxglove-bridge", *argv]
    args = parser().parse_args(remove_ros_args(argv)[1:])
    if args.backlog < 1 or not 0 <= args.port < 65536:
        print("foxglove-bridge: invalid arguments: --backlog must be positive, --port a port",
              file=sys.stderr)
        return 2
    if (args.certfile is None) != (args.keyfile is None):
        print("foxglove-bridge: invalid arguments: --certfile and --keyfile go together",
              file=sys.stderr)
        return 2
    try:
        control, control_words = control_decision(args.host, args.allow_control)
        ssl_context = (tls_context(args.certfile, args.keyfile) if args.certfile else None)
    except ValueError as exc:
        print(f"foxglove-bridge: {exc}", file=sys.stderr)
        return 2
    priority = lower_cpu_priority() if args.cpu_priority == "idle" else "normal"
    stop_on_signals()
    rclpy.init(args=argv)
    context = rclpy.get_default_context()
    bridge = None
    try:
        topics = dict(CONTRACT_TOPICS)
        if args.topics:
            probe = rclpy.create_node("foxglove_bridge_probe", start_parameter_services=False)
            rclpy.spin_once(probe, timeout_sec=1.0)  # discovery
            topics.update(_other_topics(probe, args.topics))
            probe.destroy_node()
        bridge = FoxgloveBridge(topics, args.port, args.host, context=context,
                                subscriptions=topics, backlog=args.backlog,
                                ssl_context=ssl_context, allow_control=control)
        scheme = "wss" if ssl_context else "ws"
        print(f"foxglove-bridge: {scheme}://{args.host}:{bridge.port}, {len(topics)} topics, "
              f"CPU priority {priority}; {control_words}", file=sys.stderr, flush=True)
        while context.ok():  # until SIGINT or SIGTERM (rclpy's handlers shut it down)
            time.sleep(0.1)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"foxglove-bridge: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with closing():  # a second signal waits for the end of the closing
            if bridge is not None:
                bridge.close()
            rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
