"""Zero loss at full rate: 120 000 lockstep steps, every one in the bag exactly once on every
data topic, and the memory of every process flat (the recorder streams to disk as the plant
steps, and lockstep bounds every DDS backlog to one step).

Memory is read at 10 000 and 80 000 steps counted in the growing bag. Counting decodes the bag
(seconds at 80 000 steps), so the loop is well past the count when it is read: with 100 000
steps the run had once ended, its controller gone, before the second reading."""
from pathlib import Path

import pytest
from faults_support import recorded_steps, start_runner, wait_until
from mcap.reader import make_reader

from experiment_runner.bag.reader import bag_files
from experiment_runner.recorder import DATA_TOPICS, leading_stamp_ns
from experiment_runner.testing import pids_mentioning

pytestmark = pytest.mark.graph

STEPS = 120_000


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def test_120_000_steps_all_recorded_once_with_flat_memory(tmp_path):
    runner = start_runner(tmp_path, "plant.fidelity=analytical", "trajectory.profile=cyclic",
                          "trajectory.cycles=40", f"trajectory.duration_s={STEPS / 1000}",
                          name="long")
    wait_until(lambda: recorded_steps(tmp_path, "long") >= 10_000, 300, "10 000 steps", runner,
               poll_s=2.0)  # reading a growing bag costs: do not steal the loop's CPU
    processes = pids_mentioning(str(tmp_path)) + [runner.pid]
    early = {pid: rss_mb(pid) for pid in processes}
    wait_until(lambda: recorded_steps(tmp_path, "long") >= 80_000, 600, "80 000 steps", runner,
               poll_s=5.0)
    assert runner.poll() is None, "the run ended before memory was read the second time"
    late = {pid: rss_mb(pid) for pid in processes}
    _, err = runner.communicate(timeout=600)
    assert runner.returncode == 0, err
    for pid in processes:
        assert late[pid] < 300, (pid, late[pid])
        assert late[pid] - early[pid] < 30, (pid, early[pid], late[pid])  # flat, not growing
    stamps = {topic: [] for topic in DATA_TOPICS}
    for path in bag_files(tmp_path / "bags" / "long"):
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=list(DATA_TOPICS)):
                stamps[channel.topic].append(leading_stamp_ns(message.data))
    expected = [k * 1_000_000 for k in range(STEPS)]
    for topic, seen in stamps.items():
        assert sorted(seen) == expected, topic  # every step, none twice, none missing
