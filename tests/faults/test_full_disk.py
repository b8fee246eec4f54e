"""A disk that fills (issue 27, item 1), on a 400 KB tmpfs mounted for the test (as root; skipped
with the reason where it cannot be made): the runner refuses a run whose bag cannot fit
(exit 2, one line) unless --no-space-check; with it, the recording stops before the disk is
full: one line, exit 1, and a bag every strict reader opens, complete up to its last step,
with a true metadata.yaml."""
import re
import subprocess
import warnings

import numpy as np
import pytest
import yaml
from faults_support import RUNNER
from rosbags.highlevel import AnyReader

from experiment_runner.bag.checks import log_time_decreases
from experiment_runner.bag.reader import bag_info, load_run, open_bag
from experiment_runner.bag.writer import RESERVE_BYTES, RESERVE_FILE
from experiment_runner.runner_node import build_experiment, parser
from experiment_runner.space import FIXED_MARGIN, estimate_bag
from platform_sim import contract

pytestmark = pytest.mark.graph

RUN = ("--controller", "pdf", "--set", "trajectory.cycles=4", "--name", "fault", "--quiet")
STEPS = 5150
DISK_FULL = re.compile(r"experiment-runner: fault: disk full at step (\d+) \((.+), (.+) left\); "
                       r"bag closed with (\d+) steps")


@pytest.fixture
def small_disk(tmp_path):
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mount_point)],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a 400 KB tmpfs here: {made.stderr.strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], check=True)


def runner(output, *args) -> subprocess.CompletedProcess:
    return subprocess.run([str(RUNNER), *RUN, "--output", str(output), *args],
                          capture_output=True, text=True, timeout=300)


def test_a_run_whose_bag_cannot_fit_is_refused_before_it_starts(small_disk):
    run = runner(small_disk)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert re.fullmatch(rf"experiment-runner: fault: the bag needs about .+ \({STEPS} steps at "
                        r"\d+ B a step in zstd chunks\); .+ has .+ free \(--no-space-check runs "
                        r"it anyway\)", line), line
    assert not any(small_disk.iterdir())  # nothing was started


def test_a_disk_that_fills_stops_the_recording_with_a_whole_bag(small_disk):
    run = runner(small_disk, "--no-space-check")
    assert run.returncode == 1, run.stderr
    (line,) = run.stderr.splitlines()
    match = DISK_FULL.fullmatch(line)
    assert match, line
    step, folder, steps = int(match[1]), match[2], int(match[4])
    bag = small_disk / "bags" / "fault"
    assert folder == str(bag) and 0 < steps <= step + 1 < STEPS  # N: where it stopped
    assert not (bag / RESERVE_FILE).exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no reader works around anything
        opened = open_bag(bag)
        assert opened.metadata is not None  # metadata.yaml agrees with the files
        info = bag_info(bag)
        with AnyReader([bag]) as reader:
            read = sum(1 for _ in reader.messages())
            counted = {c.topic: c.msgcount for c in reader.connections}
        record = load_run(bag)
    assert info["complete"] and read == info["message_count"]
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["message_count"] == info["message_count"]
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in metadata["topics_with_message_count"]} == counted
    for topic in (contract.CLOCK_TOPIC, contract.STATE_TOPIC, contract.COMMAND_TOPIC):
        assert counted[topic] >= steps
    # complete up to its last step: every step 0..M-1, in order, on every per-step topic
    assert np.array_equal(record.state_time_ns, np.arange(counted[contract.STATE_TOPIC])
                          * 1_000_000)
    assert np.array_equal(record.command_time_ns, np.arange(counted[contract.COMMAND_TOPIC])
                          * 1_000_000)
    assert log_time_decreases(bag) == []
    traces = list((small_disk / "logs").rglob("*.traceback"))
    assert traces == []  # a disk-full stop is an outcome, not a crash


def test_the_estimate_bounds_the_bag_closely(tmp_path):
    """The estimate the refusal rests on: above the bag's real size (minus the reserve and
    margin it keeps free), and within 10 % of it."""
    run = runner(tmp_path)
    assert run.returncode == 0, run.stderr
    bag = tmp_path / "bags" / "fault"
    size = sum(path.stat().st_size for path in bag.iterdir())
    estimate = estimate_bag(build_experiment(parser().parse_args(list(RUN))))
    payload_estimate = estimate.total_bytes - RESERVE_BYTES - FIXED_MARGIN
    assert size <= estimate.total_bytes
    assert abs(payload_estimate - size) <= 0.1 * size, (payload_estimate, size)
