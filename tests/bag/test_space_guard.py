"""BagWriter's space guard, with the free space of its filesystem stubbed: a chunk that does not
fit is not written and counted out; one after which the next might not fit is written and the
recording stops; either way the bag closes whole with a true metadata.yaml."""
import errno

import pytest
import yaml
from bag_samples import read_with_rosbags, run_payloads

from experiment_runner.bag import BagWriter
from experiment_runner.bag import writer as writer_module
from experiment_runner.bag.writer import RESERVE_FILE, DiskFullError
from platform_sim import contract

MS = 1_000_000


@pytest.mark.parametrize("free_after, chunks", [(0, 1), (10**9, 2)])
def test_the_recording_stops_before_the_disk_is_full(tmp_path, monkeypatch, free_after,
                                                     chunks):
    """Everything fits until the first chunk is written; then free_after=0 refuses the second
    chunk (its messages dropped), or the second is written with room for it but not for a
    next one (the recording stops after it, nothing dropped)."""
    payloads = run_payloads(400)
    folder = tmp_path / "bag"
    free = [10**9]
    monkeypatch.setattr(writer_module, "free_bytes", lambda _path: free[0])
    bag = BagWriter(folder, flush_every_messages=100, flush_every_s=3600.0)
    assert (folder / RESERVE_FILE).is_file()
    clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
    for step in range(100):
        bag.write(clock, payloads["clock"][step], step * MS)
    free[0] = free_after if free_after else 0
    if free_after:  # the second chunk fits, then nothing more does
        for step in range(100, 199):
            bag.write(clock, payloads["clock"][step], step * MS)
        free[0] = 20_000  # enough for this chunk's compressed payloads, not for the next
    with pytest.raises(DiskFullError) as raised:
        for step in range(199 if free_after else 100, 400):
            bag.write(clock, payloads["clock"][step], step * MS)
    assert raised.value.errno == errno.ENOSPC and "left)" in str(raised.value)
    with pytest.raises(DiskFullError):  # and it stays stopped
        bag.write(clock, payloads["clock"][0], 399 * MS)
    bag.close()
    assert not (folder / RESERVE_FILE).exists()
    times = [t for _, t in read_with_rosbags(folder)]
    assert times == [step * MS for step in range(100 * chunks)]
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["message_count"] == 100 * chunks
    assert bag.message_counts[contract.CLOCK_TOPIC] == 100 * chunks
