"""The paper's commands on small bags recorded through the real graph: the analysis of a
bag equals the in-process run, `run-paper-experiments` writes a report whose every bag exists,
and the player re-publishes a bag byte for byte."""
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from experiment_runner import analyse_cli, main, paper
from experiment_runner.bag.reader import bag_files, load_run
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.processes import start_node
from experiment_runner.testing import LATCHED_QOS
from platform_sim import contract

pytestmark = pytest.mark.graph

SHORT = paper.PaperSettings(step_record_s=0.4)  # 450 steps, the analytical plant


def short_recipe(name: str) -> paper.Recipe:
    (recipe,) = paper.select(paper.paper_recipes(SHORT), [name])
    return recipe


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    experiment = short_recipe("smc_k40_analytical").experiment
    bag = tmp_path_factory.mktemp("paper") / "bag"
    run_experiment(experiment, bag, options=RunOptions(show_progress=False))
    return experiment, bag


def raw_bag_messages(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    messages = []
    for path in bag_files(bag):
        with open(path, "rb") as stream:
            messages += [(message.log_time, message.data) for _, _, message in
                         make_reader(stream).iter_messages(topics=[topic])]
    return messages


def test_analysis_of_the_graph_bag_equals_the_in_process_run(recorded):
    experiment, bag = recorded
    graph, alone = load_run(bag), run_in_process(experiment)
    assert len(graph.state_time_ns) == experiment.steps == 450
    for name in ("state_time_ns", "position", "velocity", "applied_force_n", "command_time_ns",
                 "command_force_n", "clock_time_ns"):
        assert np.array_equal(getattr(graph, name), getattr(alone, name)), name
    for name in ("time_ns", "position", "velocity", "acceleration"):
        assert np.array_equal(getattr(graph.reference, name), getattr(alone.reference, name))
    from_bag, in_process = analyse_cli.summarise(graph), analyse_cli.summarise(alone)
    assert json.dumps(from_bag, sort_keys=True) == json.dumps(in_process, sort_keys=True)
    assert from_bag["travel"]["settled"] and from_bag["settling_absolute_band"] is not None


def test_streaming_analysis_equals_the_whole_record_analysis(recorded):
    _, bag = recorded
    whole = analyse_cli.summarise(load_run(bag))
    streamed = analyse_cli.stream_summary(bag, steps_per_chunk=64)  # eight slices
    for key in ("rms_m", "max_abs_m"):
        assert streamed["tracking"][key] == pytest.approx(whole["tracking"][key], rel=1e-9)
        assert streamed["sync"][key] == pytest.approx(whole["sync"][key], rel=1e-9, abs=1e-15)
    for motor, forces in streamed["command_force"].items():
        for key in ("rms_n", "max_abs_n"):
            assert forces[key] == pytest.approx(whole["command_force"][motor][key], rel=1e-9)


def test_analyse_bag_prints_the_metrics_and_draws_a_figure(recorded, tmp_path, capsys):
    _, bag = recorded
    assert analyse_cli.analyse_main([str(bag), "--json", "--figure",
                                     str(tmp_path / "run.png")]) == 0
    printed = capsys.readouterr().out
    summary = json.loads(printed[:printed.rindex("}") + 1])
    assert summary["state_samples"] == 450
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert analyse_cli.analyse_main([str(tmp_path / "no_bag")]) == 1


def test_run_paper_experiments_writes_a_report_whose_bags_exist(tmp_path):
    results = tmp_path / "results"
    (results / "bags" / "stale").mkdir(parents=True)  # from an earlier run: removed
    names = ["smc_k40_analytical", "pdf_reduced_analytical"]
    assert main.main(["--results", str(results), "--only", *names, "--budget", "0.4",
                      "--quiet"]) == 0
    assert sorted(p.name for p in (results / "bags").iterdir()) == sorted(names)
    metrics = json.loads((results / "metrics.json").read_text())
    report = (results / "report.md").read_text()
    for name in names:  # each bag holds its own run only (the runner node of the one before
        assert analyse_cli.foreign_messages(results / "bags" / name) == ""  # is gone)
        entry = metrics["experiments"][name]
        assert (results / entry["bag"] / "metadata.yaml").is_file()
        assert entry["metrics"]["travel"]["settled"]
        assert f"`{entry['bag']}`" in report
    for claim in metrics["claims"]:
        counter_bags = [bag for counter in claim.get("counter_experiments", [])
                        for bag in counter["bags"]]
        for bag in claim["bags"] + counter_bags:
            assert (results / bag).is_dir() or bag.endswith(("(derived)", "(not run)")), bag
        assert ("counter_experiments" in claim) == (claim["holds"] is False)
    reduction = next(c for c in metrics["claims"] if c["id"] == "reduction_gains")
    assert reduction["holds"] is not None
    assert all((results / figure["path"]).is_file() for figure in metrics["figures"])
    assert "## How the experiments were run" in report
    rebuilt_from_bags = analyse_cli.build_report_main(["--results", str(results)])
    assert rebuilt_from_bags == 0
    assert json.loads((results / "metrics.json").read_text()) == metrics


def test_run_paper_experiments_refuses_an_unknown_experiment(tmp_path, capsys):
    assert main.main(["--results", str(tmp_path), "--only", "no_such_run"]) == 2
    assert "no such experiment: no_such_run" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def start_player(ros_graph, bag: Path, *args: str):
    process = start_node("player", "experiment_runner", "player", ros_graph.env,
                         ros_graph.work_dir / "logs", extra_args=[str(bag), *args])
    ros_graph.processes.append(process)  # stopped by PID with the harness
    return process


def test_player_steps_through_the_bag_byte_for_byte_with_its_clock(recorded, ros_graph):
    _, bag = recorded
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    clocks = ros_graph.subscribe(contract.CLOCK_TOPIC, Clock)
    trajectories = ros_graph.subscribe(contract.TRAJECTORY_TOPIC, JointTrajectory, LATCHED_QOS)
    start_player(ros_graph, bag, "--step")
    recorded_states = raw_bag_messages(bag, contract.STATE_TOPIC)
    for _ in range(50):  # the first steps may go out before the probe is matched
        reply = ros_graph.call("/bag_player/step", Trigger, Trigger.Request())
        assert reply.success, reply.message
        if states:
            break
    first = [data for _, data in recorded_states].index(states[0])
    for _ in range(5):
        ros_graph.call("/bag_player/step", Trigger, Trigger.Request())
    ros_graph.wait_for(lambda: len(states) == 6, 10, "six replayed states")
    assert states == [data for _, data in recorded_states[first:first + 6]]
    clock_ns = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert clock_ns[-6:] == [t for t, _ in recorded_states[first:first + 6]]
    ros_graph.wait_for(lambda: trajectories, 10, "the latched trajectory")


def test_player_replays_a_topic_at_the_recorded_rate(recorded, ros_graph):
    _, bag = recorded
    # A deep history on both sides: the probe, a Python callback on 2 busy cores, falls behind
    # a 1 kHz topic for longer than the recorded depth of 10 messages covers.
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, deep, raw=True)
    player = start_player(ros_graph, bag, "--rate", "1", "--delay", "3", "--depth", "1000",
                          "--topics", contract.COMMAND_TOPIC)
    ros_graph.wait_for(lambda: player.exit_code() is not None, 30, "the player to finish")
    assert player.exit_code() == 0, player.log_tail()
    assert commands == [data for _, data in raw_bag_messages(bag, contract.COMMAND_TOPIC)]
