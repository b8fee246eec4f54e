"""``loop.observers``: observers that match late still see the run from step 0.

The lockstep plant waits for its controller, not for anyone watching: a probe discovered after
the move (discovery takes seconds on a busy host) misses it. With ``loop.observers`` N the plant
holds step 0 back until N readers of /platform/state beyond the controller have matched. The
probes here are plain rclpy processes started after the graph is up and waiting.
"""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from experiment_runner.testing import latest_status
from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.loop_entities import PER_STEP_QOS

pytestmark = pytest.mark.graph

PROBE = Path(__file__).with_name("state_probe.py")
STEPS = 400


class LateProbe:
    """tests/graph/state_probe.py in the graph's domain; stopped by its PID at the end."""

    def __init__(self, ros_graph, name: str) -> None:
        self.popen = subprocess.Popen(
            [sys.executable, str(PROBE), str((STEPS - 1) * 1_000_000), "120"],
            env=ros_graph.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        self.name = name

    def result(self) -> dict:
        out, err = self.popen.communicate(timeout=180)
        assert self.popen.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(5)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()


def plant_status(diagnostics: list) -> dict:
    return latest_status(diagnostics, "platform_sim")


def test_late_probes_see_the_whole_run_from_step_0(ros_graph):
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="cyclic", amplitude_m=0.002,
                                                       cycle_period_s=0.2, cycles=1), 1e-3))
    plant = ros_graph.start_plant(**{"fidelity": "analytical", "loop.observers": 2,
                                     "loop.max_steps": STEPS})
    ros_graph.start_controller("pdf")
    ros_graph.wait_for(lambda: plant_status(diagnostics).get("state_readers") == "1", 60,
                       "the plant to hold step 0 with its controller matched")
    held = plant_status(diagnostics)
    assert held["step"] == "0" and held["paused"] == "True"
    assert held["_message"].startswith("holding step 0 for observers: 1 of 3 readers")
    probes = [LateProbe(ros_graph, "first")]
    try:
        ros_graph.wait_for(lambda: plant_status(diagnostics).get("state_readers") == "2", 60,
                           "the first probe to match")
        assert plant_status(diagnostics)["step"] == "0"  # one of two: still held
        probes.append(LateProbe(ros_graph, "second"))
        results = [p.result() for p in probes]
    finally:
        for p in probes:
            p.stop()
    for result in results:
        assert result == {"count": STEPS, "first_ns": 0, "last_ns": (STEPS - 1) * 1_000_000,
                          "every_period": True}, result
    ros_graph.wait_for(lambda: plant_status(diagnostics).get("finished") == "True", 60,
                       "the run to finish")
    log = plant.log_path.read_text()
    assert log.index("holding step 0 for observers") < log.index(
        "3 readers of /platform/state matched (loop.observers 2 and the controller)"), log


def test_the_hold_is_released_by_its_parameter_and_only_holds_step_0(ros_graph):
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, PER_STEP_QOS, raw=True)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=1), 1e-3))
    ros_graph.start_plant(**{"fidelity": "analytical", "loop.observers": 5})
    ros_graph.start_controller("pdf")
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    ros_graph.wait_for(lambda: plant_status(diagnostics).get("state_readers") == "2", 60,
                       "the plant to hold step 0 with the controller and this probe matched")
    assert plant_status(diagnostics)["step"] == "0" and not states
    ok = ros_graph.set_parameters("/platform_sim", {"loop.observers": 0})
    assert ok[0].successful, ok[0].reason
    ros_graph.wait_for(lambda: len(states) > 100, 60, "the loop to run")
    assert messages.decode_state(states[0]).time_ns == 0
    results = ros_graph.set_parameters("/platform_sim", {"loop.observers": 1})
    assert not results[0].successful and "step 0 has gone out" in results[0].reason
