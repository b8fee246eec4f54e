"""The runner interrupted mid-recording: SIGINT leaves a complete bag; SIGKILL leaves a bag that
opens, loses at most the writer's flush bound, and that repair-bag makes complete."""
import signal
import subprocess
import sys
import warnings

import numpy as np
import pytest
import yaml
from faults_support import no_processes_left, recorded_steps, start_runner, wait_until
from rosbags.highlevel import AnyReader

from experiment_runner.bag.reader import bag_info, iter_messages, load_run
from experiment_runner.bag.writer import BagWriter
from platform_sim import contract

pytestmark = pytest.mark.graph

LONG_RUN = ("plant.fidelity=analytical", "trajectory.duration_s=60")
FLUSH_BOUND = BagWriter.__init__.__kwdefaults__["flush_every_messages"]


def test_sigint_mid_recording_leaves_a_complete_bag(tmp_path):
    runner = start_runner(tmp_path, *LONG_RUN)
    wait_until(lambda: recorded_steps(tmp_path) >= 1000, 60, "1000 recorded steps", runner)
    runner.send_signal(signal.SIGINT)
    _, err = runner.communicate(timeout=30)
    assert runner.returncode == 1 and "interrupted at step" in err, err
    bag = tmp_path / "bags" / "fault"
    info = bag_info(bag)
    assert info["complete"]
    run = load_run(bag)
    steps = run.state_time_ns // 1_000_000
    assert np.array_equal(steps, np.arange(steps.size)) and steps.size >= 1000
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in metadata["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert counts[contract.STATE_TOPIC] == steps.size == info["topics"][
        contract.STATE_TOPIC]["message_count"]
    wait_until(lambda: no_processes_left(tmp_path), 10, "no process left")


def test_sigkill_mid_recording_opens_and_repairs(tmp_path):
    runner = start_runner(tmp_path, *LONG_RUN)
    wait_until(lambda: recorded_steps(tmp_path) >= 1000, 60, "1000 recorded steps", runner)
    runner.kill()
    runner.wait()
    bag = tmp_path / "bags" / "fault"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torn = [m.log_time_ns for m in iter_messages(bag, [contract.STATE_TOPIC])]
    assert torn == [k * 1_000_000 for k in range(len(torn))]  # a clean prefix, nothing torn
    repair = subprocess.run([sys.executable, "-m", "experiment_runner.bag.repair", str(bag)],
                            capture_output=True, text=True, timeout=60)
    assert repair.returncode == 0, repair.stderr
    with AnyReader([bag]) as reader:  # complete again: an independent reader opens it
        states = [c for c in reader.connections if c.topic == contract.STATE_TOPIC]
        assert sum(c.msgcount for c in states) == len(torn)
    # the orphaned nodes end with their parent (PR_SET_PDEATHSIG), not left running
    wait_until(lambda: no_processes_left(tmp_path), 10, "the nodes to end with the runner")
    assert len(torn) >= 1000 - FLUSH_BOUND
