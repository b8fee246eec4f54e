"""Log time never decreases in file order in the bags the runner records (item 3 of issue 27).

`make run` takes minutes; these are a representative set of its bags, each recorded here by the
lockstep graph through run_experiment: the paper's `cyclic_pdf_reduced` (the bag where a
/diagnostics message at 2.749 s followed one at 2.750 s), and a diagnostics-heavy short run in
which a node of the test publishes /diagnostics lagging the loop by up to 400 steps (older than
the bag's closed chunks), some unstamped. BagWriter makes a decrease impossible (it reorders
within the open chunk and refuses older messages: tests/bag/test_log_time_order.py); these
check that the recorder never has a message refused and that every bag reads in order.
"""
import os
import warnings

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader

from experiment_runner import paper
from experiment_runner.bag.checks import log_time_decreases
from experiment_runner.bag.reader import bag_info, iter_messages
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import DomainLease
from platform_sim import contract, messages

pytestmark = pytest.mark.graph

PROBE = "order_probe"


def strictly_read(bag) -> int:
    """Every message through rosbags (warnings are errors); the count."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with AnyReader([bag]) as reader:
            return sum(1 for _ in reader.messages())


def test_the_cyclic_pdf_reduced_bag_is_in_log_time_order(tmp_path):
    recipe = next(r for r in paper.paper_recipes() if r.name == "cyclic_pdf_reduced")
    result = run_experiment(recipe.experiment, tmp_path / recipe.name,
                            options=RunOptions(show_progress=False))
    assert result.steps == recipe.experiment.steps
    assert log_time_decreases(result.bag) == []
    info = bag_info(result.bag)
    assert info["topics"][contract.DIAGNOSTICS_TOPIC]["message_count"] > 0
    assert strictly_read(result.bag) == info["message_count"]


def test_a_diagnostics_heavy_run_is_in_log_time_order(tmp_path, monkeypatch):
    experiment = Experiment.from_dict({
        "name": "heavy", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 3, "dwell_s": 0.05, "settle_s": 0.2}})
    with DomainLease() as lease:
        domain = lease.domain_id
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node(PROBE, context=context, start_parameter_services=False)
    publisher = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS_TOPIC,
                                      QoSProfile(depth=100,
                                                 reliability=ReliabilityPolicy.RELIABLE))
    published = []

    def lagging_diagnostics(done: int) -> None:  # every 50 ms of the run's wall time
        for lag in (0, 50, 400):
            stamp_ns = max(done - lag, 0) * 1_000_000 if lag < 400 or done > lag else 0
            status = messages.status(f"{PROBE}: lag {lag}", PROBE, "OK", "probing",
                                     {"step": done})
            publisher.publish(messages.diagnostics_message(stamp_ns, [status]))
            published.append(stamp_ns)

    try:
        result = run_experiment(experiment, tmp_path / "heavy", options=RunOptions(
            show_progress=False, domain_id=domain, on_progress=lagging_diagnostics))
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert result.steps == experiment.steps
    assert log_time_decreases(result.bag) == []
    probes = [(m.log_time_ns, m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec)
              for m in iter_messages(result.bag, [contract.DIAGNOSTICS_TOPIC])
              if m.message.status[0].hardware_id == PROBE]
    # Most were recorded (those published after the last step are not), and the late ones
    # were put at the bag's floor, after their stamp, rather than refused or written back.
    assert len(probes) >= len(published) // 2 > 30
    assert any(log_time > stamp for log_time, stamp in probes)
    assert all(log_time >= stamp for log_time, stamp in probes)
    assert strictly_read(result.bag) == bag_info(result.bag)["message_count"]
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
