"""Every step missing from a bag's per-step topics is found by its stamps (issue 27, item 2):
whatever lost it, in a bag of this runner or of another recorder; a free-running bag's
periods without a command are held periods, not gaps."""
import json

import numpy as np
import pytest
from bag_samples import STEP_NS, run_payloads, synthetic_run, write_like_ros2_bag_record

from experiment_runner.analyse_cli import analyse_main
from experiment_runner.bag import BagWriter, message_definition
from experiment_runner.bag.gaps import Gap, describe, find_gaps, step_report, steps_in
from experiment_runner.bag.writer import Topic, qos_profiles, type_description_hash
from platform_sim import contract

STEPS = 1200
FIRST = 5000  # synthetic_run starts at 5 s: step 5000 of 1 ms


def test_find_gaps_counts_each_range():
    stamps = [k * STEP_NS for k in [*range(0, 10), *range(15, 20), 21, 21, 24]]
    assert find_gaps("/t", stamps, STEP_NS, 27) == [
        Gap("/t", 10, 14, STEP_NS), Gap("/t", 20, 20, STEP_NS), Gap("/t", 22, 23, STEP_NS),
        Gap("/t", 25, 26, STEP_NS)]
    assert [g.count for g in find_gaps("/t", stamps, STEP_NS, 27)] == [5, 1, 2, 2]
    assert find_gaps("/t", stamps, STEP_NS) == find_gaps("/t", stamps, STEP_NS, 25)
    assert find_gaps("/t", [], STEP_NS, 3) == [Gap("/t", 0, 2, STEP_NS)]
    assert find_gaps("/t", stamps[1:], STEP_NS, 10) == [Gap("/t", 0, 0, STEP_NS)]
    assert str(Gap("/t", 1330, 1495, STEP_NS)) == \
        "/t: 166 steps missing, 1.330-1.495 s (steps 1330-1495)"
    assert steps_in([Gap("/t", 10, 14, STEP_NS)], 0.012, 1.0) == 3


def topics(*names_and_types):
    return [Topic(name, type_name, message_definition(type_name),
                  type_description_hash(type_name), tuple(qos_profiles("reliable")))
            for name, type_name in names_and_types]


def test_a_bag_of_another_recorder_that_dropped_messages(tmp_path, capsys):
    folder = tmp_path / "recorded"
    folder.mkdir()
    payloads = run_payloads(STEPS)
    time_ns = synthetic_run(STEPS).state_time_ns
    dropped_states = set(range(100, 150)) | {700}
    messages = []
    for k in range(STEPS):
        if k not in dropped_states:
            messages.append((contract.STATE_TOPIC, int(time_ns[k]) + 7, payloads["state"][k]))
        if k != 1199:  # its last clock message
            messages.append((contract.CLOCK_TOPIC, int(time_ns[k]) + 9, payloads["clock"][k]))
    write_like_ros2_bag_record(folder / "recorded_0.mcap", topics(
        (contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
        (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")), messages, chunked=True)
    report = step_report(folder)
    assert report.mode == "lockstep" and report.period_ns == STEP_NS
    assert report.expected_steps is None  # no configuration: the stamps bound the record
    assert report.gaps == (Gap(contract.CLOCK_TOPIC, FIRST + 1199, FIRST + 1199, STEP_NS),
                           Gap(contract.STATE_TOPIC, FIRST + 100, FIRST + 149, STEP_NS),
                           Gap(contract.STATE_TOPIC, FIRST + 700, FIRST + 700, STEP_NS))
    assert report.missing == 51
    assert report.present == {contract.CLOCK_TOPIC: STEPS - 1, contract.STATE_TOPIC: STEPS - 51}
    assert analyse_main([str(folder), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert [(g["topic"], g["first_step"], g["count"]) for g in out["gaps"]] == [
        (contract.CLOCK_TOPIC, FIRST + 1199, 1), (contract.STATE_TOPIC, FIRST + 100, 50),
        (contract.STATE_TOPIC, FIRST + 700, 1)]
    assert out["damage"] == [] and out["metrics_over_gaps"]["record"] == 51
    assert out["state_samples"] == STEPS - 51
    assert "missing steps: /platform/state: 50 steps missing, 5.100-5.149 s" in captured.err


def write_run(folder, *, lockstep: bool, missing_commands=(), missing_states=()):
    payloads = run_payloads(STEPS)
    time_ns = synthetic_run(STEPS).state_time_ns
    configuration = {"experiment": {"plant": {"loop.period_s": 0.001,
                                              "loop.lockstep": lockstep,
                                              "loop.max_steps": FIRST + STEPS}}}
    with BagWriter(folder, custom_data={"configuration": json.dumps(configuration)}) as bag:
        state = bag.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")
        command = bag.add_topic(contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState")
        clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
        for k in range(STEPS):
            t = int(time_ns[k])
            bag.write(clock, payloads["clock"][k], t)
            if k not in missing_states:
                bag.write(state, payloads["state"][k], t)
            if k not in missing_commands:
                bag.write(command, payloads["command"][k], t)


def test_a_configured_lockstep_bag_counts_from_step_0_to_its_last(tmp_path):
    """The runner's configuration says where the steps start (0) and end (max_steps): the
    steps before the first stamp and after the last are missing too."""
    folder = tmp_path / "run"
    write_run(folder, lockstep=True, missing_commands={3})
    report = step_report(folder)
    assert report.expected_steps == FIRST + STEPS
    assert [(g.topic, g.first_step, g.last_step) for g in report.gaps] == [
        (contract.CLOCK_TOPIC, 0, FIRST - 1), (contract.STATE_TOPIC, 0, FIRST - 1),
        (contract.COMMAND_TOPIC, 0, FIRST - 1), (contract.COMMAND_TOPIC, FIRST + 3, FIRST + 3)]


def test_a_free_running_bag_reports_held_periods_not_gaps(tmp_path):
    folder = tmp_path / "free"
    write_run(folder, lockstep=False, missing_commands={10, 11, 12, 400},
              missing_states={600})
    report = step_report(folder)
    assert report.mode == "free-running"
    assert [(g.first_step, g.count) for g in report.held if g.first_step >= FIRST] == [
        (FIRST + 10, 3), (FIRST + 400, 1)]
    assert all(g.topic != contract.COMMAND_TOPIC for g in report.gaps)
    assert Gap(contract.STATE_TOPIC, FIRST + 600, FIRST + 600, STEP_NS) in report.gaps
    assert any("held periods" in line for line in report.lines())


@pytest.mark.parametrize("kind", ["ours", "foreign"])
def test_a_complete_bag_has_no_gap(tmp_path, kind):
    folder = tmp_path / kind
    if kind == "ours":
        write_run(folder, lockstep=True)
        report = step_report(folder)
        # the configured steps before the synthetic run's start are its only gaps
        assert {g.first_step for g in report.gaps} == {0}
        return
    folder.mkdir()
    payloads = run_payloads(STEPS)
    time_ns = synthetic_run(STEPS).state_time_ns
    write_like_ros2_bag_record(folder / f"{kind}_0.mcap", topics(
        (contract.STATE_TOPIC, "sensor_msgs/msg/JointState")),
        [(contract.STATE_TOPIC, int(t), payloads["state"][k]) for k, t in enumerate(time_ns)],
        chunked=True)
    report = step_report(folder)
    assert report.gaps == () and report.present == {contract.STATE_TOPIC: STEPS}
    assert describe(report, folder) == f"{folder}: no step missing (lockstep, steps by their " \
                                       "stamps)"
    assert np.all(np.diff(time_ns) == STEP_NS)
