"""Latched topics for every subscriber, whenever it subscribes: a client that subscribes to a
transient-local channel after its message was relayed gets that message at once (as
foxglove_bridge gives each subscriber its own transient-local delivery), on the runner's bridge,
the standalone bridge and the player's; and the late joiner computes a finite tracking error from
the reference it got, as the shipped layout's script does."""
import base64
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_prefix
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from experiment_runner.bag.reader import CONFIGURATION_TOPIC, load_run
from experiment_runner.experiment import Experiment
from experiment_runner.foxglove_bridge import FoxgloveBridge, free_port
from experiment_runner.foxglove_client import (
    ProtocolClient,
    start_ws_protocol_client,
    ws_protocol_missing,
    ws_protocol_result,
)
from experiment_runner.foxglove_gate import LEGACY_SUBPROTOCOL
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import DomainLease, graph_environment
from platform_sim import contract

LIB = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner"
TRAJECTORY, STATE = contract.TRAJECTORY_TOPIC, contract.STATE_TOPIC
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def decode(channel: dict, data: bytes):
    schema = Schema(id=channel["id"], name=channel["schemaName"], encoding="ros2msg",
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for("cdr", schema)(data)


def seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def reference_at(trajectory, t_s: float) -> float:
    """The travel's reference at ``t_s``: the layout script's interpolation, in Python."""
    column = list(trajectory.joint_names).index("platform_y")
    start = seconds(trajectory.header.stamp)
    times = np.array([start + seconds(p.time_from_start) for p in trajectory.points])
    travel = np.array([p.positions[column] for p in trajectory.points])
    return float(np.interp(t_s, times, travel))


def messages_of(client: ProtocolClient, subscription: int) -> list[tuple[int, bytes]]:
    return client.messages.get(subscription, [])


def test_a_late_subscriber_gets_the_last_latched_message_at_once():
    """No ROS: the bridge alone, one latched and one ordinary channel."""
    bridge = FoxgloveBridge({TRAJECTORY: "trajectory_msgs/msg/JointTrajectory",
                             "/chatter": "std_msgs/msg/String"}, free_port())
    try:
        early = ProtocolClient(bridge.port)
        early.wait_for(lambda: TRAJECTORY in early.channels, 10, "channels")
        early_sub = early.subscribe(TRAJECTORY)
        chatter_sub = early.subscribe("/chatter")
        first, last = b"\x00\x01\x00\x00first", b"\x00\x01\x00\x00last"
        early.pump(0.3)  # subscribed before anything is relayed
        for data in (first, last):
            bridge.relay(TRAJECTORY, data, 0)
            bridge.relay("/chatter", data, 5)
        early.wait_for(lambda: len(messages_of(early, early_sub)) >= 2, 10, "both relayed")
        assert messages_of(early, early_sub) == [(0, first), (0, last)]

        late = ProtocolClient(bridge.port, subprotocols=[LEGACY_SUBPROTOCOL])
        late.wait_for(lambda: TRAJECTORY in late.channels, 10, "channels")
        late_sub = late.subscribe(TRAJECTORY)
        late_chatter = late.subscribe("/chatter")
        late.wait_for(lambda: messages_of(late, late_sub), 10, "the latched message")
        late.pump(0.3)
        assert messages_of(late, late_sub) == [(0, last)]  # the last only, once
        assert messages_of(late, late_chatter) == []  # an ordinary topic is not replayed
        early.pump(0.3)
        # The SDK does not say which sink a client is: the early one gets it once more.
        assert messages_of(early, early_sub)[2:] in ([], [(0, last)])
        assert len(messages_of(early, chatter_sub)) == 2
        if (missing := ws_protocol_missing()) is None:  # Foxglove's own client, joining late
            result = ws_protocol_result(start_ws_protocol_client(bridge.port, [TRAJECTORY]), 40)
            assert result["returncode"] == 0 and not result["errors"], result
            assert base64.b64decode(result["messages"][TRAJECTORY]["data"]) == last
        early.close()
        late.close()
    finally:
        bridge.close()
    if missing:
        pytest.skip(f"(the Python clients passed) Foxglove's TypeScript client: {missing}")


def long_run(tmp_path: Path) -> Path:
    experiment = Experiment.from_dict({
        "name": "late", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 200, "dwell_s": 0.05, "settle_s": 0.2}})
    path = tmp_path / "late.yaml"
    path.write_text(yaml.safe_dump(experiment.to_dict()))
    return path


def check_late_joiner(port: int, states_needed: int = 300) -> dict[int, float]:
    """A client joining while states flow: it gets the trajectory at once and computes the
    tracking error at every state it receives from then on: {state stamp in ns: error}."""
    late = ProtocolClient(port, subprotocols=[LEGACY_SUBPROTOCOL])
    try:
        late.wait_for(lambda: {TRAJECTORY, STATE} <= set(late.channels), 30, "channels")
        trajectory_sub = late.subscribe(TRAJECTORY)
        late.wait_for(lambda: messages_of(late, trajectory_sub), 5,
                      "the reference, at once, for a late joiner")
        states_sub = late.subscribe(STATE)
        late.wait_for(lambda: len(messages_of(late, states_sub)) >= states_needed, 60,
                      f"{states_needed} states")
        trajectory = decode(late.channels[TRAJECTORY], messages_of(late, trajectory_sub)[0][1])
        errors = {}
        for stamp_ns, data in messages_of(late, states_sub):
            state = decode(late.channels[STATE], data)
            errors[stamp_ns] = (reference_at(trajectory, seconds(state.header.stamp))
                                - state.position[contract.Y])
        return errors
    finally:
        late.close()


def check_against_the_bag(errors: dict[int, float], bag: Path) -> None:
    """The late joiner's errors are finite and the ones the bag's reference and states give
    at the same stamps (a wrong or missing reference, time base or column would differ)."""
    assert errors and np.all(np.isfinite(list(errors.values()))), list(errors.values())[:5]
    run = load_run(bag)
    at = {int(t): k for k, t in enumerate(run.state_time_ns)}
    stamps = [t for t in errors if t in at]
    assert len(stamps) == len(errors), "states the bag does not hold"
    rows = [at[t] for t in stamps]
    expected = np.interp(np.array(stamps) * 1e-9, run.reference.time_ns * 1e-9,
                         run.reference.position[:, 0]) - run.position[rows, contract.Y]
    np.testing.assert_allclose([errors[t] for t in stamps], expected, rtol=0, atol=1e-12)
    reference = expected + run.position[rows, contract.Y]
    assert np.ptp(reference) > 1e-3, "the window saw no motion: a weak check"


@pytest.mark.graph
def test_a_client_joining_the_runner_during_the_run_gets_the_reference(tmp_path):
    port = free_port()
    runner = subprocess.Popen(
        [str(LIB / "runner"), "--quiet", "--output", str(tmp_path), "--foxglove", str(port),
         "--experiment", str(long_run(tmp_path))],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        early = ProtocolClient(port)  # the run is under way: states have been relayed
        early.wait_for(lambda: STATE in early.channels, 30, "channels")
        states = early.subscribe(STATE)
        early.wait_for(lambda: len(messages_of(early, states)) >= 200, 60, "200 states")
        early.close()
        errors = check_late_joiner(port)
        if (missing := ws_protocol_missing()) is None:
            result = ws_protocol_result(start_ws_protocol_client(
                port, [TRAJECTORY, CONFIGURATION_TOPIC]), 40)
            assert result["returncode"] == 0 and not result["errors"], result
    except (AssertionError, OSError, TimeoutError) as exc:
        runner.kill()
        raise AssertionError(f"{exc!r}; the runner said: {runner.communicate()[1]}") from exc
    finally:
        runner.send_signal(signal.SIGINT)
        try:
            runner.wait(30)
        except subprocess.TimeoutExpired:
            runner.kill()
            runner.wait()
    check_against_the_bag(errors, tmp_path / "bags" / "late")
    if missing:
        pytest.skip(f"(the Python late joiner passed) Foxglove's TypeScript client: {missing}")


@pytest.mark.graph
def test_a_late_client_of_the_standalone_bridge_gets_the_latched_topics(ros_graph):
    port = free_port()
    ros_graph.start("foxglove_bridge", "experiment_runner", "foxglove_bridge",
                    arguments=["--port", str(port)])
    probe = ros_graph.probe
    ros_graph.wait_for(lambda: probe.count_subscribers(CONFIGURATION_TOPIC) >= 1, 30,
                       "the bridge's latched subscription")
    publisher = probe.create_publisher(String, CONFIGURATION_TOPIC, LATCHED_QOS)
    publisher.publish(String(data="name: late"))
    early = ProtocolClient(port)
    try:
        early.wait_for(lambda: CONFIGURATION_TOPIC in early.channels, 30, "channels")
        early_sub = early.subscribe(CONFIGURATION_TOPIC)
        early.wait_for(lambda: messages_of(early, early_sub), 20, "the configuration relayed")
    finally:
        early.close()
    late = ProtocolClient(port, subprotocols=[LEGACY_SUBPROTOCOL])
    try:
        late.wait_for(lambda: CONFIGURATION_TOPIC in late.channels, 30, "channels")
        late_sub = late.subscribe(CONFIGURATION_TOPIC)
        late.wait_for(lambda: messages_of(late, late_sub), 5, "the configuration, at once")
        assert decode(late.channels[CONFIGURATION_TOPIC],
                      messages_of(late, late_sub)[0][1]).data == "name: late"
    finally:
        late.close()


@pytest.mark.graph
def test_a_late_client_of_the_player_gets_the_reference(tmp_path):
    experiment = Experiment.from_dict({
        "name": "replayed", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 3, "dwell_s": 0.05, "settle_s": 0.2}})
    run = run_experiment(experiment, tmp_path / "bag", options=RunOptions(show_progress=False))
    port = free_port()
    with DomainLease() as lease:
        player = subprocess.Popen(
            [str(LIB / "player"), str(run.bag), "--foxglove", str(port), "--rate", "0.2"],
            env=graph_environment(lease.domain_id), stderr=subprocess.PIPE, text=True)
        try:
            early = ProtocolClient(port)
            early.wait_for(lambda: STATE in early.channels, 20, "channels")
            states = early.subscribe(STATE)
            early.wait_for(lambda: len(messages_of(early, states)) >= 100, 60, "100 states")
            early.close()  # the trajectory, the first step's, was relayed long before
            errors = check_late_joiner(port, states_needed=100)
        finally:
            player.send_signal(signal.SIGINT)
            try:
                player.wait(30)
            except subprocess.TimeoutExpired:
                player.kill()
                player.wait()
    check_against_the_bag(errors, run.bag)
