"""The whole loop over real DDS: the controller in its own process, the plant hosted by the
recording runner. What they publish and what the bag holds must be the lockstep loop, step by
step."""
import dataclasses
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from experiment_runner.bag.reader import bag_files, iter_messages, load_run
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.testing import latest_status, payload_digests
from platform_sim import contract, messages
from platform_sim.loop_entities import PER_STEP_QOS

pytestmark = pytest.mark.graph

DATA_TOPICS = (contract.CLOCK_TOPIC, contract.STATE_TOPIC, contract.COMMAND_TOPIC,
               contract.TRAJECTORY_TOPIC)


def short_cyclic(controller: str = "pdf", **plant) -> Experiment:
    return Experiment.from_dict({
        "name": f"short_{controller}", "controller": controller,
        "plant": {"fidelity": "analytical", **plant},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 1, "dwell_s": 0.05, "settle_s": 0.2}})


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    experiment = short_cyclic("smc")
    bag = tmp_path_factory.mktemp("graph") / "bag"
    progress: list[int] = []
    result = run_experiment(experiment, bag, options=RunOptions(show_progress=False,
                                                                on_progress=progress.append))
    return experiment, result, progress


def test_every_step_is_in_the_bag_once_and_decodes(recorded):
    experiment, result, progress = recorded
    assert result.steps == experiment.steps
    # on_progress saw the count of complete steps rise to the last (every 50 ms of the run)
    assert progress == sorted(progress) and progress[-1] == experiment.steps, progress[-5:]
    stamps = {t: [] for t in DATA_TOPICS}
    decoder = DecoderFactory()
    decoders = {}
    with open(bag_files(result.bag)[0], "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.id not in decoders:
                decoders[channel.id] = decoder.decoder_for(channel.message_encoding, schema)
            decoded = decoders[channel.id](message.data)  # every message decodes
            if channel.topic in stamps:
                stamps[channel.topic].append(message.log_time)
                if channel.topic != contract.TRAJECTORY_TOPIC:
                    stamp = decoded.clock if channel.topic == contract.CLOCK_TOPIC else \
                        decoded.header.stamp
                    assert stamp.sec * 10**9 + stamp.nanosec == message.log_time
    period_ns = round(experiment.period_s * 1e9)
    expected = list(range(0, experiment.steps * period_ns, period_ns))
    for topic in (contract.CLOCK_TOPIC, contract.STATE_TOPIC, contract.COMMAND_TOPIC):
        assert stamps[topic] == expected, topic  # every step, in order, none twice
    assert len(stamps[contract.TRAJECTORY_TOPIC]) == 1


def test_the_loop_moves_the_platform_and_commands_answer_their_states(recorded):
    experiment, result, _ = recorded
    run = load_run(result.bag)
    assert np.array_equal(run.command_time_ns, run.state_time_ns)
    assert np.array_equal(run.clock_time_ns, run.state_time_ns)
    assert np.all(np.diff(run.clock_time_ns) == round(experiment.period_s * 1e9))
    assert run.command_force_n.shape == (experiment.steps, 2)
    assert np.all(np.isfinite(run.command_force_n))
    y = run.position[:, contract.Y]
    reference = np.interp(run.state_time_ns, run.reference.time_ns, run.reference.position[:, 0])
    peak = np.argmax(reference)
    assert reference[peak] == pytest.approx(0.03)
    assert abs(y[peak] - reference[peak]) < 1e-4  # it followed the 30 mm move
    assert run.configuration["experiment"] == experiment.with_changes(
        plant=run_plant(experiment, result)).to_dict()


def run_plant(experiment: Experiment, result):
    """The plant configuration the runner used: the experiment's, with its loop wiring."""
    loop = dataclasses.replace(experiment.plant.loop, max_steps=result.steps)
    return dataclasses.replace(experiment.plant, loop=loop)


def test_graph_run_equals_the_in_process_run_exactly(recorded):
    experiment, result, _ = recorded
    graph = load_run(result.bag)
    alone = run_in_process(experiment)
    for name in ("state_time_ns", "position", "velocity", "applied_force_n", "command_force_n"):
        assert np.array_equal(getattr(graph, name), getattr(alone, name)), name


def test_graph_run_with_a_delay_over_one_period_equals_the_in_process_run(tmp_path):
    """1.5 periods of computation delay: the plant node's drives hold the last two commands
    exactly as the in-process machine does."""
    experiment = short_cyclic("pdf", drive={"computation_delay_s": 1.5e-3})
    result = run_experiment(experiment, tmp_path / "bag", options=RunOptions(show_progress=False))
    graph, alone = load_run(result.bag), run_in_process(experiment)
    for name in ("state_time_ns", "position", "velocity", "applied_force_n", "command_force_n"):
        assert np.array_equal(getattr(graph, name), getattr(alone, name)), name
    undelayed = run_in_process(short_cyclic("pdf"))
    assert not np.array_equal(graph.applied_force_n, undelayed.applied_force_n)


# A slide with more friction (so that a stop brakes it within the travel), drives too weak to
# catch up after a stop (the saturation alarm fires), and a 5 mm following-error limit.
ALARMING = Experiment.from_dict({
    "name": "alarming", "controller": "smc",
    "plant": {"fidelity": "analytical", "platform": {"mu_s": 0.2},
              "drive": {"force_limit_n": 30.0}, "loop": {"saturation_alarm_s": 0.005}},
    "controller_parameters": {"following_error_limit_m": 0.005},
    "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                   "cycles": 1, "dwell_s": 0.05, "settle_s": 0.3}})
# Step -> service calls before that step's command. Each of them but the refused servo on at
# 112 (the e-stop is latched) changes the run if it comes one step later. Saturation alarms
# follow the servo on at 90 and the resets at 118 and 440, and the following-error alarm the
# second of them; the controller's reset at 440 comes as the returning reference passes the
# stopped platform, and after the last reset the loop holds again.
DRIVE_EVENTS = {80: ["servo_off"], 90: ["servo_on"], 105: ["reset_alarm"],
                108: ["emergency_stop"], 112: ["servo_on"], 118: ["reset_alarm"],
                440: ["reset_alarm", "controller_reset_alarm"], 560: ["reset_alarm"]}


def drive_event_services(controller_node: str) -> dict:
    return {"servo_on": ("/platform/servo_on", SetBool, SetBool.Request(data=True)),
            "servo_off": ("/platform/servo_on", SetBool, SetBool.Request(data=False)),
            "emergency_stop": ("/platform/emergency_stop", Trigger, Trigger.Request()),
            "reset_alarm": ("/platform/reset_alarm", Trigger, Trigger.Request()),
            "controller_reset_alarm": (f"/{controller_node}/reset_alarm", Trigger,
                                       Trigger.Request())}


def first_by_stamp(cdrs, decode) -> dict:
    out = {}
    for cdr in cdrs:
        stamp, value = decode(cdr)
        out.setdefault(stamp, value)
    return out


def test_graph_run_with_alarms_an_e_stop_and_resets_equals_the_in_process_run(ros_graph):
    """The services are called while the plant holds the event's step back
    (loop.pause_at_step): in lockstep they act from exactly that step's command on."""
    experiment, steps = ALARMING, ALARMING.steps
    alone = run_in_process(experiment, drive_events=DRIVE_EVENTS)
    fired = " | ".join(d.message for d in alone.diagnostics)
    for alarm in ("force saturation", "excess following error", "emergency stop"):
        assert alarm in fired
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, PER_STEP_QOS, raw=True)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, PER_STEP_QOS, raw=True)
    pauses = sorted(DRIVE_EVENTS)
    ros_graph.start_controller(experiment.controller, **experiment.controller_ros_parameters())
    ros_graph.start_plant(**{**experiment.plant_parameters(), "loop.max_steps": steps,
                             "loop.pause_at_step": pauses[0]})
    # The reference last: without it the controller answers nothing and the plant re-sends
    # step 0, so the probe is matched with both before the first step is taken.
    ros_graph.wait_for(lambda: states and ros_graph.probe.count_publishers(
        contract.COMMAND_TOPIC) >= 1, 60, "the probe to match plant and controller")
    ros_graph.publish_trajectory(experiment.reference())
    services = drive_event_services(experiment.spec.node_name)
    replies = []
    for step, release in zip(pauses, [*pauses[1:], 0], strict=True):
        ros_graph.wait_for(lambda s=step: latest_status(diagnostics, "platform_sim").get(
            "paused") == "True" and latest_status(diagnostics, "platform_sim")["step"] == str(s),
            60, f"the plant to pause at step {step}")
        for name in DRIVE_EVENTS[step]:
            replies.append((step, name, ros_graph.call(*services[name]).success))
        result = ros_graph.set_parameters("/platform_sim", {"loop.pause_at_step": release})
        assert result[0].successful, result[0].reason
    assert [r for r in replies if not r[2]] == [(112, "servo_on", False)]
    ros_graph.wait_for(lambda: latest_status(diagnostics, "platform_sim").get("finished")
                       == "True", 120, "the last step")
    graph_states = first_by_stamp(states, lambda c: (messages.decode_state(c).time_ns,
                                                     messages.decode_state(c)))
    graph_commands = first_by_stamp(commands, messages.decode_command)
    assert sorted(graph_states) == sorted(graph_commands) == alone.state_time_ns.tolist()
    stamps = alone.state_time_ns.tolist()
    for name, rows in (("position", [graph_states[t].position for t in stamps]),
                       ("velocity", [graph_states[t].velocity for t in stamps]),
                       ("applied_force_n", [graph_states[t].applied_force_n for t in stamps]),
                       ("command_force_n", [graph_commands[t] for t in stamps])):
        assert np.array_equal(np.array(rows), getattr(alone, name)), name


def test_the_bag_opens_in_rosbags_without_warnings(recorded):
    from rosbags.highlevel import AnyReader
    experiment, result, _ = recorded
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with AnyReader([result.bag]) as reader:
            count = 0
            for connection, _, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)
                count += 1
            assert count == reader.message_count > 3 * experiment.steps


def test_same_configuration_gives_the_same_bag_even_under_load(recorded, tmp_path):
    experiment, result, _ = recorded
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        again = run_experiment(experiment, tmp_path / "again",
                               options=RunOptions(show_progress=False))
    finally:
        for p in burners:
            p.kill()
            p.wait()
    assert payload_digests(again.bag, DATA_TOPICS) == payload_digests(result.bag, DATA_TOPICS)


def test_runner_executable_records_a_bag_and_exits_zero(tmp_path):
    from ament_index_python.packages import get_package_prefix
    runner = f"{get_package_prefix('experiment_runner')}/lib/experiment_runner/runner"
    done = subprocess.run(
        [runner, "--controller", "pdf", "--name", "cli", "--quiet", "--output", str(tmp_path),
         "--set", "plant.fidelity=analytical", "--set", "trajectory.profile=step",
         "--set", "trajectory.amplitude_m=0.001", "--set", "trajectory.settle_s=0.1"],
        env=dict(os.environ), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    run = load_run(tmp_path / "bags" / "cli")
    assert run.position.shape[0] == 150


def test_a_finished_run_leaves_nothing_behind_in_its_domain(tmp_path):
    """A second run in the same process and the same domain sees only its own reference."""
    from experiment_runner.processes import DomainLease
    with DomainLease() as lease:
        domain = lease.domain_id
    options = RunOptions(show_progress=False, domain_id=domain)
    runs = {}
    for amplitude in (0.001, 0.002):
        e = Experiment.from_dict({"name": f"step_{amplitude * 1e3:.0f}mm", "controller": "pdf",
                                  "plant": {"fidelity": "analytical"},
                                  "trajectory": {"profile": "step", "amplitude_m": amplitude,
                                                 "settle_s": 0.1}})
        runs[amplitude] = (e, run_experiment(e, tmp_path / f"bag_{amplitude}", options=options))
    e, result = runs[0.002]
    trajectories = [m for m in iter_messages(result.bag, [contract.TRAJECTORY_TOPIC])]
    assert len(trajectories) == 1
    assert np.array_equal(load_run(result.bag).command_force_n,
                          run_in_process(e).command_force_n)
