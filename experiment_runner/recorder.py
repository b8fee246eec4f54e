"""Recording the graph into a rosbag2 MCAP bag: the exact CDR bytes that crossed DDS.

The recorder lives in the process that hosts the plant. The per-step topics reach it through the
plant's tap: the bytes the plant publishes on /clock and the state, and the command bytes it
received and applied. So the loop carries no second reader of any per-step topic, and recording
costs the loop a few microseconds of writing per step instead of a DDS delivery. Each per-step
message is stamped with its step's simulated time, which is also the bag's log time, so a player
paces the bag right. The ledger checks every step arrives on every data topic exactly once:
repeats (after an alarm reset the plant re-sends the current step) are dropped, a gap is an
error. The runner's own latched messages are recorded as it publishes them, /diagnostics (low
rate, from every node) and the parameter changes on /parameter_events (a gain tuned during the
run) through raw subscriptions, at their stamp or, if a later chunk is closed already, at
the bag's log-time floor (BagWriter keeps log time non-decreasing in file order). The
recorder's own entities have no QoS-event handlers: each would be a waitable the executor
walks on every step of the plant it shares the process with (see platform_sim.loop_entities).
"""
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterEvent
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from experiment_runner.bag.writer import BagWriter, DiskFullError, format_bytes
from platform_sim import contract
from platform_sim.loop_entities import NO_PUBLISHER_EVENTS, NO_SUBSCRIPTION_EVENTS

DATA_TOPICS = {contract.CLOCK_TOPIC: Clock, contract.STATE_TOPIC: JointState,
               contract.COMMAND_TOPIC: JointState}
EVENT_TOPICS = {contract.DIAGNOSTICS_TOPIC: DiagnosticArray}
PARAMETER_EVENTS_TOPIC = "/parameter_events"


def type_name(msg_type: type) -> str:
    """``sensor_msgs/msg/JointState`` for the class ``sensor_msgs.msg.JointState``."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def leading_stamp_ns(cdr: bytes) -> int:
    """The stamp a Clock or a Header-first message starts with (sec int32, nanosec uint32)."""
    sec, nanosec = struct.unpack_from("<iI" if cdr[1] == 1 else ">iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


class GapError(RuntimeError):
    """A step is missing on a data topic: the bag would silently lack it."""


@dataclass
class StepLedger:
    """Which steps each data topic has delivered; steps are complete when all have them."""

    period_ns: int
    topics: tuple[str, ...]
    next_step: dict[str, int] = field(default_factory=dict)
    repeats: int = 0

    def __post_init__(self) -> None:
        self.next_step = {t: 0 for t in self.topics}

    def offer(self, topic: str, stamp_ns: int) -> bool:
        """True if this message is the topic's next step (record it), False for a repeat."""
        step, rest = divmod(stamp_ns, self.period_ns)
        expected = self.next_step[topic]
        if rest or step > expected:
            raise GapError(f"{topic}: got stamp {stamp_ns} ns, expected step {expected} "
                           f"({expected * self.period_ns} ns)")
        if step < expected:
            self.repeats += 1
            return False
        self.next_step[topic] = expected + 1
        return True

    @property
    def complete_steps(self) -> int:
        return min(self.next_step.values())


class Recorder:
    """The bag of one run, fed by the plant's tap, the runner's publications and /diagnostics."""

    def __init__(self, node: Node, writer: BagWriter, period_ns: int,
                 on_error: Callable[[str], None], on_event: Callable[[bytes], None],
                 callback_group: CallbackGroup | None = None) -> None:
        """``callback_group``: of the event subscriptions (``subscriptions``), e.g.
        loop_entities.ServedOutsideExecutors to serve them with the plant's commands."""
        self.node, self.writer = node, writer
        self.ledger = StepLedger(period_ns, tuple(DATA_TOPICS))
        self._on_error = on_error
        self._on_event = on_event
        self.error = ""
        self._channels = {topic: writer.add_topic(topic, type_name(msg_type),
                                                  {"depth": contract.PER_STEP_HISTORY_DEPTH})
                          for topic, msg_type in DATA_TOPICS.items()}
        subscribed = [(msg_type, topic, self._event_callback(
            writer.add_topic(topic, type_name(msg_type), "reliable")))
            for topic, msg_type in EVENT_TOPICS.items()]
        # Parameter changes at run time (live tuning), at the simulated time the loop is at.
        self._parameters_channel = writer.add_topic(PARAMETER_EVENTS_TOPIC,
                                                    type_name(ParameterEvent), "reliable")
        subscribed.append((ParameterEvent, PARAMETER_EVENTS_TOPIC, self._on_parameter_event))
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.subscriptions = tuple(
            node.create_subscription(msg_type, topic, callback, qos, raw=True,
                                     event_callbacks=NO_SUBSCRIPTION_EVENTS,
                                     callback_group=callback_group)
            for msg_type, topic, callback in subscribed)

    @property
    def complete_steps(self) -> int:
        return self.ledger.complete_steps

    def record_step(self, topic: str, cdr: bytes, stamp_ns: int) -> None:
        """The plant's tap: one per-step message, written unless it repeats a step."""
        if self.error:
            return
        try:
            fresh = self.ledger.offer(topic, stamp_ns)
        except GapError as exc:
            self.error = str(exc)
            self._on_error(self.error)
            return
        if fresh:
            try:
                self.writer.write(self._channels[topic], cdr, stamp_ns)
            except DiskFullError as exc:
                self._disk_full(exc, stamp_ns // self.ledger.period_ns)

    def _disk_full(self, exc: DiskFullError, step: int) -> None:
        """The writer stopped before the disk was full: the run ends, its bag whole."""
        if not self.error:
            self.error = (f"disk full at step {step} ({exc.folder}, "
                          f"{format_bytes(exc.free_bytes)} left)")
            self._on_error(self.error)

    @property
    def steps_in_bag(self) -> int:
        """Steps every data topic has in the bag (after a disk-full stop, fewer than
        complete_steps: the chunk that did not fit is not in it)."""
        counts = self.writer.message_counts
        return min(counts[topic] for topic in DATA_TOPICS)

    def publish_latched(self, topic: str, msg_type: type, cdr: bytes) -> None:
        """Publish ``cdr`` on ``topic`` (reliable, transient local) and record those bytes."""
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_publisher(msg_type, topic, qos,
                                   event_callbacks=NO_PUBLISHER_EVENTS).publish(cdr)
        self.writer.write(self.writer.add_topic(topic, type_name(msg_type), "transient_local"),
                          cdr, 0)
        self.writer.flush()  # a chunk of its own: the loop's chunks are measured apart

    def _on_parameter_event(self, cdr: bytes) -> None:
        """Changes only: every node announces its declarations at start-up too."""
        if deserialize_message(cdr, ParameterEvent).changed_parameters:
            self._write_event(self._parameters_channel, cdr, self._event_time(
                self.ledger.complete_steps * self.ledger.period_ns))

    def _write_event(self, channel: int, cdr: bytes, log_time_ns: int) -> None:
        try:
            self.writer.write(channel, cdr, log_time_ns)
        except DiskFullError as exc:
            self._disk_full(exc, self.ledger.complete_steps)

    def _event_time(self, stamp_ns: int) -> int:
        """An event's log time: its stamp, or, if it comes after a chunk later than that
        was closed, the bag's floor (log time never decreases in file order; a reader takes
        a /diagnostics message's time from its header)."""
        return max(stamp_ns, self.writer.log_time_floor_ns)

    def _event_callback(self, channel: int):
        def callback(cdr: bytes) -> None:
            self._write_event(channel, cdr, self._event_time(leading_stamp_ns(cdr)))
            self._on_event(cdr)
        return callback
