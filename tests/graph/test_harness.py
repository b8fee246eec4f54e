"""The documented test harness drives real nodes; start order never matters in lockstep."""
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.model.parameters import PlatformParameters

pytestmark = pytest.mark.graph


def test_probe_steps_the_plant_in_lockstep(ros_graph):
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    ros_graph.start_plant(**{"fidelity": "analytical", "loop.max_steps": 200})
    ros_graph.act_as_controller(lambda m: np.array([5.0, 5.0]))
    ros_graph.wait_for(lambda: len(states) >= 200, 30, "200 states")
    parsed = [messages.decode_state(s) for s in states]
    stamps = sorted({m.time_ns for m in parsed})
    assert stamps == [k * 1_000_000 for k in range(200)]  # one period per step, no gap
    y = [m.position[contract.Y] for m in parsed]
    # 10 N against Coulomb friction W mu_s, the last state at 0.199 s: y = a t^2 / 2
    platform = PlatformParameters()
    a = (10.0 - platform.weight_n * platform.mu_s) / platform.mass_kg
    assert y[-1] == pytest.approx(0.5 * a * 0.199**2, rel=0.02)


@pytest.mark.parametrize("controller_first", [True, False])
def test_start_order_does_not_matter(ros_graph, controller_first):
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="step", amplitude_m=0.001,
                                                       settle_s=0.5), 1e-3))
    starts = [lambda: ros_graph.start_controller("pdf"),
              lambda: ros_graph.start_plant(**{"fidelity": "analytical",
                                               "loop.max_steps": 300})]
    first, second = starts if controller_first else starts[::-1]
    first()
    ros_graph.wait_for(lambda: ros_graph.probe.count_publishers(contract.COMMAND_TOPIC)
                       + ros_graph.probe.count_publishers(contract.STATE_TOPIC) >= 1, 30,
                       "the first node")
    second()
    # The probe may miss a node's first messages (DDS drops what precedes matching); the
    # plant's own account is the evidence: it only finishes when every step was answered.
    ros_graph.wait_for(lambda: any(s.message == "finished 300 steps" for d in diagnostics
                                   for s in d.status), 60, "the plant to finish 300 steps")


def test_close_destroys_the_probe_once_its_spin_has_stopped(tmp_path):
    """Nothing of a closed harness is left to the garbage collector: destroyed later, under
    another test's nodes, rclpy entities of a shut-down context can crash the process."""
    from experiment_runner.testing import GraphHarness

    harness = GraphHarness(tmp_path)
    harness.subscribe(contract.STATE_TOPIC, JointState)
    harness.publisher(contract.COMMAND_TOPIC, JointState)
    spinning = [t for t in threading.enumerate() if t.name == "test-probe-spin"]
    assert len(spinning) == 1
    harness.close()
    assert not spinning[0].is_alive()
    assert not [*harness.probe.subscriptions, *harness.probe.publishers]
    assert not harness.context.ok()
