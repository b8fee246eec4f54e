"""Recording the graph into a rosbag2 MCAP bag: the exact CDR bytes that crossed DDS.

Subscriptions are raw (no decoding on the hot path). Each data topic carries one message per
step, stamped with the step's simulated time, which is also the bag's log time, so a player
paces the bag right. The ledger checks every step arrives on every data topic exactly once:
repeats (the plant re-sends step 0 at start-up) are dropped, a gap is an error. The recorder
acknowledges complete steps on /experiment/recorder_ack; the plant never runs more than its
window ahead of that, so nothing is lost however slow the disk is.
"""
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt64
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.bag.writer import BagWriter
from platform_sim import contract

CONFIGURATION_TOPIC = "/experiment/configuration"
DATA_TOPICS = {contract.CLOCK_TOPIC: Clock, contract.STATE_TOPIC: JointState,
               contract.COMMAND_TOPIC: JointState}
LATCHED_TOPICS = {contract.TRAJECTORY_TOPIC: JointTrajectory, CONFIGURATION_TOPIC: String}
EVENT_TOPICS = {contract.DIAGNOSTICS_TOPIC: DiagnosticArray}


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
    """Raw subscriptions of ``node`` on the graph's topics, written into ``writer``."""

    def __init__(self, node: Node, writer: BagWriter, period_ns: int, window_steps: int,
                 on_error: Callable[[str], None], on_event: Callable[[bytes], None]) -> None:
        self.writer = writer
        self.ledger = StepLedger(period_ns, tuple(DATA_TOPICS))
        self.ack_every = max(1, window_steps // 4)
        self._acked = 0
        self._on_error = on_error
        self._on_event = on_event
        self.error = ""
        data_qos = QoSProfile(depth=contract.PER_STEP_HISTORY_DEPTH,
                              reliability=ReliabilityPolicy.RELIABLE)
        latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        event_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        # Latched: an acknowledgement sent before the plant's subscription matched still
        # arrives, so the handshake cannot deadlock on a lost first ack.
        self.ack_pub = node.create_publisher(UInt64, contract.RECORDER_ACK_TOPIC, latched_qos)
        for topic, msg_type in DATA_TOPICS.items():
            channel = writer.add_topic(topic, type_name(msg_type),
                                       {"depth": contract.PER_STEP_HISTORY_DEPTH})
            node.create_subscription(msg_type, topic, self._data_callback(topic, channel),
                                     data_qos, raw=True)
        for topic, msg_type in LATCHED_TOPICS.items():
            channel = writer.add_topic(topic, type_name(msg_type), "transient_local")
            node.create_subscription(msg_type, topic, self._latched_callback(channel),
                                     latched_qos, raw=True)
        for topic, msg_type in EVENT_TOPICS.items():
            channel = writer.add_topic(topic, type_name(msg_type), "reliable")
            node.create_subscription(msg_type, topic, self._event_callback(channel),
                                     event_qos, raw=True)

    @property
    def complete_steps(self) -> int:
        return self.ledger.complete_steps

    def _data_callback(self, topic: str, channel: int):
        ledger, write = self.ledger, self.writer.write

        def callback(cdr: bytes) -> None:
            if self.error:
                return
            stamp_ns = leading_stamp_ns(cdr)
            try:
                fresh = ledger.offer(topic, stamp_ns)
            except GapError as exc:
                self.error = str(exc)
                self._on_error(self.error)
                return
            if fresh:
                write(channel, cdr, stamp_ns)
                if ledger.complete_steps >= self._acked + self.ack_every or self._acked == 0:
                    self.acknowledge()
        return callback

    def acknowledge(self) -> None:
        done = self.ledger.complete_steps
        if done > self._acked:
            self._acked = done
            self.ack_pub.publish(UInt64(data=done))

    def _latched_callback(self, channel: int):
        def callback(cdr: bytes) -> None:
            self.writer.write(channel, cdr, 0)
        return callback

    def _event_callback(self, channel: int):
        def callback(cdr: bytes) -> None:
            self.writer.write(channel, cdr, leading_stamp_ns(cdr))
            self._on_event(cdr)
        return callback
