"""Write and read throughput on a lockstep-shaped bag (printed, not asserted: timings vary).

BAG_BENCH_MESSAGES sets the size (default 30 000; the report's numbers use 300 000).
"""
import os
import time

from bag_samples import run_payloads, synthetic_run

from experiment_runner.bag import BagWriter, iter_messages, load_run
from platform_sim import contract

MESSAGES = int(os.environ.get("BAG_BENCH_MESSAGES", "30000"))


def test_throughput(tmp_path, capsys):
    payloads = run_payloads(100)
    steps = MESSAGES // 3
    time_ns = synthetic_run(100).state_time_ns[0] + 1_000_000 * (
        __import__("numpy").arange(steps))
    folder = tmp_path / "bench"
    with BagWriter(folder) as bag:
        state = bag.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")
        command = bag.add_topic(contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState")
        clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", "sensor_data")
        step_payloads = [(payloads["state"][k % 100], payloads["command"][k % 100],
                          payloads["clock"][k % 100]) for k in range(100)]
        times = time_ns.tolist()
        start = time.perf_counter()
        for k in range(steps):
            state_payload, command_payload, clock_payload = step_payloads[k % 100]
            t = times[k]
            bag.write(state, state_payload, t)
            bag.write(command, command_payload, t)
            bag.write(clock, clock_payload, t)
        write_s = time.perf_counter() - start
    payload_bytes = sum(len(p) for p in step_payloads[0]) / 3
    file_bytes = sum(p.stat().st_size for p in folder.glob("*.mcap"))

    start = time.perf_counter()
    read = sum(1 for _ in iter_messages(folder))
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    record = load_run(folder)
    load_s = time.perf_counter() - start
    assert read == 3 * steps and record.position.shape == (steps, 8)
    with capsys.disabled():
        print(f"\n{3 * steps} messages of {payload_bytes:.0f} B on average, bag {file_bytes} B "
              f"(zstd): write {3 * steps / write_s:,.0f} msg/s "
              f"({write_s / (3 * steps) * 1e6:.2f} us/msg), iter_messages "
              f"{read / read_s:,.0f} msg/s, load_run {read / load_s:,.0f} msg/s")
