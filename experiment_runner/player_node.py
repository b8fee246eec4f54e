"""``bag-player`` (``ros2 run experiment_runner player``): replay a bag onto its topics.

Examples::

    bag-player results/bags/cyclic_smc                  # at the recorded rate
    bag-player results/bags/cyclic_smc --rate 0.1       # ten times slower
    bag-player results/bags/cyclic_smc --step           # one step per call of ~/step:
    ros2 service call /bag_player/step std_srvs/srv/Trigger

Every topic is re-published with the type the bag names (its Python message package must be
installed) and the QoS it was recorded with (reliability, durability, depth of the first
offered profile), as the recorded CDR bytes, unchanged. A "step" is every message that shares
one log time: in this project's bags, one control period (clock, state, command). /clock
(rosgraph_msgs/Clock) is published from the log time before each step, so nodes with
``use_sim_time`` follow the replay; the bag's own /clock topic is then not replayed (it would
be a second clock). As with ``ros2 bag play``, a subscriber slower than the replay loses
what overflows the recorded history depth: replay slower, step, or raise ``--depth``. Any ROS
tool (rqt, PlotJuggler, Foxglove's bridge, ``ros2 topic echo``)
can watch an experiment again this way. Ctrl-C (SIGINT) or SIGTERM stops cleanly, exit 0.

Reads closed MCAP files, compressed or not, split or not; a bag whose recorder was killed
needs ``repair-bag`` first. Steps missing from the bag (found by their stamps) are named in a
warning at the start.
"""
import argparse
import contextlib
import heapq
import importlib
import sys
import time
from collections.abc import Iterable, Iterator
from operator import itemgetter
from pathlib import Path

import rclpy
import yaml
from mcap.reader import make_reader
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from experiment_runner.bag.gaps import step_report
from experiment_runner.bag.reader import bag_files, mcap_overview
from platform_sim import contract
from platform_sim.node_main import STOP_POLL_S, close_nodes, spin_until_stopped
from platform_sim.stopping import closing, stop_on_signals, stop_requested

RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
               "best_effort": ReliabilityPolicy.BEST_EFFORT}
DURABILITY = {"volatile": DurabilityPolicy.VOLATILE,
              "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def message_class(type_name: str) -> type:
    """``sensor_msgs/msg/JointState`` -> the class sensor_msgs.msg.JointState."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def recorded_qos(channel_metadata: dict[str, str], depth: int | None = None) -> QoSProfile:
    """The first offered QoS profile a rosbag2 channel carries (rclpy's default without one),
    its history depth replaced by ``depth`` if given."""
    profiles = yaml.safe_load(channel_metadata.get("offered_qos_profiles") or "[]") or [{}]
    first = profiles[0]
    return QoSProfile(
        history=(HistoryPolicy.KEEP_ALL if first.get("history") == "keep_all"
                 else HistoryPolicy.KEEP_LAST),
        depth=depth or max(1, int(first.get("depth") or 10)),
        reliability=RELIABILITY.get(first.get("reliability"), ReliabilityPolicy.RELIABLE),
        durability=DURABILITY.get(first.get("durability"), DurabilityPolicy.VOLATILE))


def raw_messages(folder: Path, topics: set[str]) -> Iterator[tuple[int, str, bytes]]:
    """(log time, topic, CDR bytes) of the bag's messages on ``topics``, in log-time order
    across its split files."""
    with contextlib.ExitStack() as files:
        streams = []
        for path in bag_files(folder):
            reader = make_reader(files.enter_context(open(path, "rb")))
            streams.append((message.log_time, channel.topic, message.data)
                           for _, channel, message in reader.iter_messages(
                               topics=list(topics), log_time_order=True))
        yield from heapq.merge(*streams, key=itemgetter(0))


def steps(messages: Iterable[tuple[int, str, bytes]]) -> Iterator[tuple[int, list]]:
    """Messages grouped by log time: (log time, [(topic, bytes), ...])."""
    group_time, group = None, []
    for log_time_ns, topic, data in messages:
        if group and log_time_ns != group_time:
            yield group_time, group
            group = []
        group_time = log_time_ns
        group.append((topic, data))
    if group:
        yield group_time, group


class BagPlayer(Node):
    """Publishers for a bag's topics, and one step of the replay at a time."""

    def __init__(self, bag: Path, topics: list[str] | None, publish_clock: bool,
                 depth: int | None = None) -> None:
        super().__init__("bag_player")
        self.bag = Path(bag)
        self.publish_clock = publish_clock
        self.publishers_by_topic = {}
        for overview in map(mcap_overview, bag_files(self.bag)):
            for channel in overview.channels.values():
                if channel.topic in self.publishers_by_topic or (
                        topics and channel.topic not in topics) or (
                        publish_clock and channel.topic == contract.CLOCK_TOPIC):
                    continue
                schema = overview.schemas.get(channel.schema_id)
                try:
                    msg_type = message_class(schema.name)
                except (AttributeError, ImportError, ValueError):
                    self.get_logger().warning(f"{channel.topic}: type "
                                              f"{schema.name if schema else '?'} is not "
                                              "installed; not replayed")
                    continue
                self.publishers_by_topic[channel.topic] = self.create_publisher(
                    msg_type, channel.topic, recorded_qos(channel.metadata, depth))
        if not self.publishers_by_topic:
            raise ValueError(f"{self.bag}: no topic to replay")
        self.clock_publisher = (self.create_publisher(Clock, contract.CLOCK_TOPIC, 10)
                                if publish_clock else None)
        self.pending_steps = steps(raw_messages(self.bag, set(self.publishers_by_topic)))
        self.steps_played = 0
        self.tap = None  # (topic, CDR bytes, log time): also handed every message published

    def publish_step(self, log_time_ns: int, messages: list) -> None:
        """/clock at the step's log time, then the step's messages as recorded."""
        if self.clock_publisher is not None:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(log_time_ns, 1_000_000_000)
            messages = [(contract.CLOCK_TOPIC, serialize_message(clock)), *messages]
        for topic, data in messages:
            (self.clock_publisher if topic == contract.CLOCK_TOPIC and self.clock_publisher
             else self.publishers_by_topic[topic]).publish(data)
            if self.tap is not None:
                self.tap(topic, data, log_time_ns)
        self.steps_played += 1

    def serve_steps(self) -> None:
        """``~/step`` (std_srvs/Trigger): publish one step per call."""
        def step(_request, response):
            item = next(self.pending_steps, None)
            if item is not None:
                self.publish_step(*item)
            response.success = item is not None
            response.message = ("end of the bag" if item is None else
                                f"step {self.steps_played}: t = {item[0] * 1e-9:.9f} s")
            return response
        self.create_service(Trigger, "~/step", step)


def _spin_until(executor: SingleThreadedExecutor, deadline: float) -> None:
    """Spin until ``deadline`` or a stop signal (taken between two spins, as
    node_main.spin_until_stopped says why)."""
    with closing():
        while (left := deadline - time.monotonic()) > 0 and not stop_requested():
            executor.spin_once(timeout_sec=min(left, STOP_POLL_S))


def play_at_rate(player: BagPlayer, executor: SingleThreadedExecutor, rate: float) -> None:
    """Each step at its log time, scaled by ``rate`` (2 = twice as fast); late steps are
    published at once, so the replay catches up rather than drifts."""
    start_wall = first_time_ns = None
    for log_time_ns, messages in player.pending_steps:
        if start_wall is None:
            start_wall, first_time_ns = time.monotonic(), log_time_ns
        _spin_until(executor, start_wall + (log_time_ns - first_time_ns) * 1e-9 / rate)
        player.publish_step(log_time_ns, messages)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bag-player", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, help="a rosbag2 folder (metadata.yaml and .mcap files)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--rate", type=float, default=1.0,
                      help="replay speed: 1 the recorded rate (default), 0.1 ten times slower")
    mode.add_argument("--step", action="store_true",
                      help="publish one step per call of the ~/step service (std_srvs/Trigger)")
    p.add_argument("--topics", nargs="+", help="replay only these topics")
    p.add_argument("--delay", type=float, default=0.0,
                   help="seconds to wait before the first step, for subscribers to connect")
    p.add_argument("--depth", type=int,
                   help="history depth of every publisher (default: as recorded)")
    p.add_argument("--no-clock", action="store_true",
                   help="do not publish /clock from the log times (replay the bag's own)")
    p.add_argument("--foxglove", type=int, metavar="PORT",
                   help="also serve the replay to Foxglove on ws://127.0.0.1:PORT")
    return p


def _warn_of_gaps(player: Node, bag: Path) -> None:
    """Say which steps the bag lacks (by their stamps) before replaying it without them."""
    try:
        report = step_report(bag)
    except (OSError, ValueError) as exc:  # a damaged chunk: the replay meets it too
        player.get_logger().warning(f"{bag}: steps not checked: {exc}")
        return
    for line in report.lines() if report is not None else ():
        player.get_logger().warning(f"{bag}: replayed without them: {line}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else ["bag-player", *argv]
    args = parser().parse_args(remove_ros_args(argv)[1:])
    if args.rate <= 0 or (args.depth is not None and args.depth < 1):
        print("bag-player: invalid arguments: --rate and --depth must be positive",
              file=sys.stderr)
        return 2
    stop_on_signals()
    player = executor = bridge = None
    try:
        rclpy.init(args=argv)
        executor = SingleThreadedExecutor()
        try:
            player = BagPlayer(args.bag, args.topics, publish_clock=not args.no_clock,
                               depth=args.depth)
        except (OSError, ValueError) as exc:
            print(f"bag-player: {exc}", file=sys.stderr)
            return 1
        executor.add_node(player)
        _warn_of_gaps(player, args.bag)
        if args.foxglove is not None:
            from experiment_runner.foxglove_bridge import for_player  # (it imports this module)
            bridge = for_player(player, args.foxglove)
        _spin_until(executor, time.monotonic() + args.delay)
        if args.step:
            player.serve_steps()
            player.get_logger().info(f"{args.bag}: call {player.get_name()}/step to advance")
            spin_until_stopped(executor)
        else:
            play_at_rate(player, executor, args.rate)
            player.get_logger().info(f"{args.bag}: {player.steps_played} steps replayed")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError as exc:  # the bridge's port is taken
        print(f"bag-player: foxglove bridge: {exc}", file=sys.stderr)
        return 1
    finally:
        if bridge is not None:
            bridge.close()
        close_nodes(executor, player)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
