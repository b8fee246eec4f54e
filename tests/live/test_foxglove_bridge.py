"""The Foxglove bridge seen from a client that is not ours (experiment_runner.foxglove_client,
on the plain websockets library): what it advertises, what it relays, live tuning and the platform
services through the protocol, and that no client, however slow or gone, touches the run."""
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_prefix
from builtin_interfaces.msg import Time
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.msg import Log
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from websockets.exceptions import ConnectionClosed

from experiment_runner.bag.reader import iter_messages, load_run
from experiment_runner.bag.schemas import message_definition
from experiment_runner.experiment import Experiment
from experiment_runner.foxglove_bridge import (
    CONTRACT_TOPICS,
    PER_STEP_TOPICS,
    foxglove_parameter,
    free_port,
    log_time_function,
    lower_cpu_priority,
    service_schema,
    split_parameter_name,
)
from experiment_runner.foxglove_client import ProtocolClient
from experiment_runner.foxglove_gate import LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.player_node import raw_messages
from experiment_runner.processes import DomainLease, graph_environment
from experiment_runner.recorder import PARAMETER_EVENTS_TOPIC
from experiment_runner.testing import payload_digests
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement
from platform_sim.loop_entities import PER_STEP_QOS

LIB = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner"
PK1V = "/pdf_controller.pk1v"


def cyclic(cycles: int, name: str = "live") -> Experiment:
    return Experiment.from_dict({
        "name": name, "controller": "pdf", "plant": {"fidelity": "analytical"},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": cycles, "dwell_s": 0.05, "settle_s": 0.2}})


def decode(channel: dict, data: bytes):
    schema = Schema(id=channel["id"], name=channel["schemaName"], encoding="ros2msg",
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for("cdr", schema)(data)


# -- pure helpers ----------------------------------------------------------------------------
def test_parameter_names_and_values_map_both_ways():
    assert split_parameter_name("/pdf_controller.design_model.mass_kg") == (
        "/pdf_controller", "design_model.mass_kg")
    with pytest.raises(ValueError, match="expected /<node>.<parameter>"):
        split_parameter_name("pk1v")
    assert foxglove_parameter("/a.b", 1600.0).get_value() == 1600.0
    assert isinstance(foxglove_parameter("/a.b", 1600.0).get_value(), float)


def test_service_schemas_are_the_srv_halves():
    schema = service_schema("std_srvs/srv/SetBool")
    assert schema.request.schema.data.decode().startswith("bool data")
    assert schema.response.schema.data.decode().startswith("bool success")
    assert service_schema("std_srvs/srv/Trigger").request.schema.data == b""


def test_a_refused_idle_priority_is_reported_and_the_bridge_runs_on(monkeypatch):
    """Where SCHED_IDLE is refused (a sandbox, not Linux), the start-up line says the bridge
    runs at the normal priority, and why; it is not a reason to stop."""
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert lower_cpu_priority() == ("normal (SCHED_IDLE not available: [Errno 1] Operation not"
                                    " permitted)")
    monkeypatch.delattr(os, "SCHED_IDLE")
    assert lower_cpu_priority().startswith("normal (SCHED_IDLE not available: ")


def test_log_times_are_the_bags_stamps_or_the_arrival():
    state = messages.encode_state(contract.PlatformMeasurement(
        7_000_000, np.zeros(8), np.zeros(8), np.zeros(2)))
    assert log_time_function(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")(state) == \
        7_000_000
    log = serialize_message(Log(stamp=Time(sec=3, nanosec=5), msg="constants come first"))
    assert log_time_function("/rosout", "rcl_interfaces/msg/Log")(log) == 3_000_000_005
    assert log_time_function(contract.TRAJECTORY_TOPIC,
                             "trajectory_msgs/msg/JointTrajectory")(b"") == 0  # as latched
    before = time.time_ns()
    chatter = serialize_message(String(data="no stamp"))
    assert before <= log_time_function("/chatter", "std_msgs/msg/String")(chatter) <= \
        time.time_ns()


# -- in the runner: advertise, relay, tune, stop ---------------------------------------------
@pytest.mark.graph
def test_runner_bridge_relays_tunes_the_gain_and_stops_the_platform(tmp_path):
    port = free_port()
    experiment = cyclic(200)  # 80 s: longer than the test, which ends it by an e-stop
    experiment_file = tmp_path / "live.yaml"
    experiment_file.write_text(yaml.safe_dump(experiment.to_dict()))
    runner = subprocess.Popen(
        [str(LIB / "runner"), "--quiet", "--output", str(tmp_path), "--foxglove", str(port),
         "--experiment", str(experiment_file)],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = ProtocolClient(port, subprotocols=[LEGACY_SUBPROTOCOL])  # as ws-protocol's
        client.wait_for(lambda: set(CONTRACT_TOPICS) <= set(client.channels), 30, "channels")
        assert client.ws.subprotocol == LEGACY_SUBPROTOCOL
        assert {"parameters", "services"} <= set(client.server_info["capabilities"])
        for topic, type_name in CONTRACT_TOPICS.items():
            channel = client.channels[topic]
            assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (
                "cdr", "ros2msg", type_name)
            assert channel["schema"] == message_definition(type_name)

        states = client.subscribe(contract.STATE_TOPIC)
        client.wait_for(lambda: len(client.messages.get(states, [])) >= 50, 60, "50 states")
        for log_time, data in client.messages[states][:50]:
            state = decode(client.channels[contract.STATE_TOPIC], data)
            assert tuple(state.name) == contract.STATE_JOINTS
            stamp = state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec
            assert stamp == log_time and stamp % round(experiment.period_s * 1e9) == 0

        everything = client.get_parameters([])
        assert everything[PK1V] == experiment.controller_config().pk1v
        assert "/platform_sim.loop.period_s" in everything
        client.send("subscribeParameterUpdates", parameterNames=[PK1V])
        assert client.set_parameters({PK1V: 1200}) == {PK1V: 1200.0}
        update = client.reply("parameterValues", id=None)  # pushed from the node's parameter event
        assert update["parameters"] == [{"name": PK1V, "value": 1200.0, "type": "float64"}]
        assert client.get_parameters([PK1V]) == {PK1V: 1200.0}
        refused = client.set_parameters({PK1V: -5.0})
        assert refused == {PK1V: 1200.0}  # the node's value, unchanged
        status = client.reply("status")
        assert "pk1v" in status["message"] and "out of range" in status["message"]

        client.wait_for(lambda: set(SERVICE_NAMES) <= set(client.services), 10, "services")
        answer = client.call_service("/platform/emergency_stop",
                                     serialize_message(Trigger.Request()))
        assert answer["op"] == "serviceCallResponse", answer
        response = deserialize_message(answer["payload"], Trigger.Response)
        assert response.success and "emergency stop" in response.message
        client.close()
        _, stderr = runner.communicate(timeout=60)
    except (AssertionError, OSError, TimeoutError, ConnectionClosed) as exc:
        runner.kill()
        raise AssertionError(f"{exc!r}; the runner said: {runner.communicate()[1]}") from exc
    finally:
        runner.kill()
        runner.wait()
    assert runner.returncode == 1 and "emergency stop" in stderr, stderr

    bag = tmp_path / "bags" / experiment.name
    changes = [(m.log_time_ns, p.name, p.value.double_value)
               for m in iter_messages(bag, [PARAMETER_EVENTS_TOPIC])
               for p in m.message.changed_parameters]
    assert [c[1:] for c in changes] == [("pk1v", 1200.0)]  # the refused one is not there
    change_step = changes[0][0] // round(experiment.period_s * 1e9)
    graph = load_run(bag).command_force_n
    nominal = run_in_process(experiment).command_force_n[:len(graph)]
    differ = np.flatnonzero(np.any(graph != nominal, axis=1))
    # Exactly the nominal loop until the change, another gain from the next commands on.
    assert differ.size and change_step - 2 <= differ[0] <= change_step + 2, (
        differ[:3], change_step)


SERVICE_NAMES = ("/platform/servo_on", "/platform/emergency_stop", "/platform/reset_alarm")


# -- standalone: many clients, a stalled one, one that leaves; and the player ----------------
@pytest.mark.graph
def test_the_standalone_bridge_reads_a_per_step_topic_only_while_a_client_watches_it(ros_graph):
    """Each DDS reader costs every write of the loop: the bridge has one for a per-step topic
    while, and only while, a client is subscribed to its channel."""
    port = free_port()
    ros_graph.start("foxglove_bridge", "experiment_runner", "foxglove_bridge",
                    arguments=["--port", str(port)])
    probe = ros_graph.probe

    def readers() -> dict[str, int]:
        return {topic: probe.count_subscribers(topic) for topic in PER_STEP_TOPICS}
    ros_graph.wait_for(lambda: probe.count_subscribers(contract.DIAGNOSTICS_TOPIC) >= 1, 30,
                       "the bridge's event subscriptions")
    idle = dict.fromkeys(PER_STEP_TOPICS, 0)
    assert readers() == idle
    client = ProtocolClient(port, subprotocols=[SDK_SUBPROTOCOL])
    try:
        client.wait_for(lambda: set(PER_STEP_TOPICS) <= set(client.channels), 30, "channels")
        watching = {**idle, contract.STATE_TOPIC: 1}
        states = client.subscribe(contract.STATE_TOPIC)
        ros_graph.wait_for(lambda: readers() == watching, 10, "a reader of the states only")
        publisher = probe.create_publisher(JointState, contract.STATE_TOPIC, PER_STEP_QOS)
        state = messages.encode_state(PlatformMeasurement(5_000_000, np.zeros(8), np.zeros(8),
                                                          np.zeros(2)))

        def relayed() -> bool:
            publisher.publish(state)
            return bool(client.messages.get(states))
        client.wait_for(relayed, 10, "a state relayed")
        assert client.messages[states][0] == (5_000_000, state)

        client.send("unsubscribe", subscriptionIds=[states])
        ros_graph.wait_for(lambda: readers() == idle, 10, "no reader after unsubscribing")
        client.subscribe(contract.STATE_TOPIC)
        ros_graph.wait_for(lambda: readers() == watching, 10, "a reader again")
    finally:
        client.close()
    ros_graph.wait_for(lambda: readers() == idle, 10, "no reader once the client has left")


def thread_policies(pid: int) -> dict[int, int]:
    """The scheduling policy of every thread of a process, by thread id."""
    policies = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            policies[int(tid)] = os.sched_getscheduler(int(tid))
        except ProcessLookupError:  # a thread that ended meanwhile
            pass
    return policies


@pytest.mark.graph
def test_every_thread_of_the_standalone_bridge_runs_at_the_cpu_priority_asked(ros_graph):
    """Idle by default, so that a bridge woken by the loop's messages never takes a core from
    the loop; normal when asked. Every thread: DDS's and the WebSocket server's inherit it."""
    expected = {"idle": os.SCHED_IDLE, "normal": os.SCHED_OTHER}
    bridges = {}
    for priority in expected:
        port = free_port()
        arguments = ["--port", str(port)] + (["--cpu-priority", priority]
                                             if priority != "idle" else [])
        bridges[priority] = (port, ros_graph.start(f"bridge_{priority}", "experiment_runner",
                                                   "foxglove_bridge", arguments=arguments))
    for priority, (port, process) in bridges.items():
        client = ProtocolClient(port)  # the server's threads are up, and a DDS reader's
        try:
            client.wait_for(lambda c=client: contract.STATE_TOPIC in c.channels, 30, "channels")
            client.subscribe(contract.STATE_TOPIC)
            time.sleep(0.5)
            policies = thread_policies(process.pid)
        finally:
            client.close()
        assert len(policies) >= 6, policies  # Python's, rclpy's, DDS's, the server's
        assert set(policies.values()) == {expected[priority]}, (priority, policies)
        assert f"CPU priority {priority}" in process.log_path.read_text(), process.log_tail()


def _reader(client: ProtocolClient, stop: threading.Event, leave_after: int | None) -> None:
    client.subscriptions = {topic: client.subscribe(topic) for topic in CONTRACT_TOPICS}
    states = client.subscriptions[contract.STATE_TOPIC]
    while not stop.is_set():
        client.pump()
        if leave_after is not None and len(client.messages.get(states, [])) >= leave_after:
            break
    client.close()


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """The run without any bridge."""
    experiment = cyclic(3, "baseline")
    bag = tmp_path_factory.mktemp("baseline") / "bag"
    return experiment, run_experiment(experiment, bag, options=RunOptions(show_progress=False))


def _release_once_watched(port: int, stop: threading.Event, failures: list) -> None:
    """Release a run held at step 1 (``loop.pause_at_step``) through the bridge's parameters
    once the plant's diagnostics count a second reader of its states (the controller's, then
    the bridge's): DDS matches a third participant on its own time, and the loop waits for
    no viewer, so without the hold a short run can end before the bridge sees it (CI: a
    client got no state; another run: 185 of 1750 from step 1565 on)."""
    try:
        client = ProtocolClient(port)
        try:
            client.wait_for(lambda: contract.DIAGNOSTICS_TOPIC in client.channels, 30,
                            "channels")
            diagnostics = client.subscribe(contract.DIAGNOSTICS_TOPIC)

            def watched() -> bool:
                for _, data in client.messages.pop(diagnostics, []):
                    for status in decode(client.channels[contract.DIAGNOSTICS_TOPIC],
                                         data).status:
                        values = {pair.key: pair.value for pair in status.values}
                        if values.get("paused") == "True" and \
                                int(values.get("state_readers", 0)) >= 2:
                            return True
                return stop.is_set()
            client.wait_for(watched, 60, "the plant to count the bridge's reader")
            if not stop.is_set():
                client.set_parameters({"/platform_sim.loop.pause_at_step": 0})
        finally:
            client.close()
    except Exception as exc:  # noqa: BLE001 (re-raised by the test)
        failures.append(exc)


@pytest.mark.graph
def test_no_client_can_touch_the_run_or_its_bag(baseline, tmp_path):
    """The run is held at step 1 until the bridge reads the plant's states
    (``_release_once_watched``), and the bridge runs at the normal CPU priority: at its
    default, the idle one, it gets only the CPU time the graph leaves over, and a loaded
    2-core host can leave it too little to relay this short run (here, with one busy process
    beside the test: no state or clock, 953 commands). What a client does to the run is the
    same at either priority; that the idle bridge relays is the watching test's."""
    experiment, without = baseline
    held = experiment.to_dict()
    held["plant"]["loop.pause_at_step"] = 1
    with DomainLease() as lease:
        domain = lease.domain_id
    port = free_port()
    bridge = subprocess.Popen([str(LIB / "foxglove_bridge"), "--port", str(port),
                               "--cpu-priority", "normal"],
                              env=graph_environment(domain), stderr=subprocess.PIPE, text=True)
    stop, threads, failures = threading.Event(), [], []
    try:
        clients = [ProtocolClient(port) for _ in range(5)]
        for client in clients:
            client.wait_for(lambda c=client: set(CONTRACT_TOPICS) <= set(c.channels), 30,
                            "channels")
        stalled = clients.pop()  # subscribes to everything, then never reads again
        for topic in CONTRACT_TOPICS:
            stalled.subscribe(topic)
        threads = [threading.Thread(target=_reader, args=(c, stop, 200 if i == 0 else None))
                   for i, c in enumerate(clients)]
        threads.append(threading.Thread(target=_release_once_watched,
                                        args=(port, stop, failures)))
        for thread in threads:
            thread.start()
        with_bridge = run_experiment(Experiment.from_dict(held), tmp_path / "bag",
                                     options=RunOptions(show_progress=False, domain_id=domain))
    finally:
        stop.set()
        for thread in threads:
            thread.join(10)
        bridge.send_signal(signal.SIGINT)
        try:
            bridge.wait(10)
        except subprocess.TimeoutExpired:
            bridge.kill()
            bridge.wait()
    assert not failures, failures
    assert bridge.returncode == 0, bridge.stderr.read()
    assert with_bridge.steps == experiment.steps
    topics = (*PER_STEP_TOPICS, contract.TRAJECTORY_TOPIC)
    assert payload_digests(with_bridge.bag, topics) == payload_digests(without.bag, topics)

    def arrived(client: ProtocolClient, topic: str) -> list[tuple[int, bytes]]:
        return client.messages.get(client.subscriptions[topic], [])

    recorded = set(recorded_states(with_bridge.bag))
    left, *staying = clients
    for client in staying:  # whatever arrived is exactly what the bag holds, in step order
        received = arrived(client, contract.STATE_TOPIC)
        assert received, {topic: len(arrived(c, topic)) for c in clients for topic in topics}
        assert set(received) <= recorded
        for topic in PER_STEP_TOPICS:
            times = [t for t, _ in arrived(client, topic)]
            assert times == sorted(times), topic  # (step 0 repeats: the plant's handshake)
    assert 200 <= len(arrived(left, contract.STATE_TOPIC)) < experiment.steps


def recorded_states(bag: Path) -> list[tuple[int, bytes]]:
    return [(t, bytes(data)) for t, _, data in raw_messages(bag, {contract.STATE_TOPIC})]


@pytest.mark.graph
def test_the_player_serves_the_bag_it_replays(baseline, tmp_path):
    experiment, run = baseline
    port = free_port()
    with DomainLease() as lease:
        player = subprocess.Popen(
            [str(LIB / "player"), str(run.bag), "--foxglove", str(port), "--delay", "5",
             "--rate", "0.5"],
            env=graph_environment(lease.domain_id), stderr=subprocess.PIPE, text=True)
        try:
            client = ProtocolClient(port, subprotocols=[LEGACY_SUBPROTOCOL])
            client.wait_for(lambda: contract.STATE_TOPIC in client.channels, 20, "channels")
            states = client.subscribe(contract.STATE_TOPIC)
            client.wait_for(lambda: len(client.messages.get(states, [])) >= experiment.steps,
                            60, "every state")
            assert player.wait(30) == 0, player.stderr.read()
        finally:
            player.kill()
            player.wait()
    assert client.messages[states] == recorded_states(run.bag)
