"""``make bench``: the cost of each layer, against the bare rclpy limit measured in the same run.

(a) a bare rclpy ping-pong of the graph's per-step messages (the limit of a lockstep step);
(b) the lockstep graph's cost per step, high-fidelity plant and PDF at 1 ms, without and with
recording; (c) the same experiment in-process; (d) the bag writer alone; (e) the analysis of the
recorded bag; and the peak memory of every process. Printed, and written to results/bench.json.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from experiment_runner.bag.reader import load_run
from experiment_runner.bag.writer import BagWriter
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.processes import DomainLease, graph_environment
from experiment_runner.testing import GraphHarness
from platform_sim import contract, messages
from platform_sim.config import PlantConfig
from platform_sim.contract import PlatformMeasurement


def experiment(seconds: float) -> Experiment:
    return Experiment.from_dict({
        "name": "bench", "controller": "pdf", "plant": {"fidelity": "high_fidelity"},
        "trajectory": {"profile": "cyclic", "cycles": max(1, int(seconds / 1.2)),
                       "duration_s": seconds}})


def pingpong_us(steps: int) -> float:
    with DomainLease() as lease:
        env = graph_environment(lease.domain_id)
        pong = subprocess.Popen([sys.executable, "-m", "benchmarks.pingpong", "pong"], env=env,
                                start_new_session=True)
        try:
            done = subprocess.run([sys.executable, "-m", "benchmarks.pingpong", "ping",
                                   str(steps)], env=env, capture_output=True, text=True,
                                  timeout=600, check=True)
        finally:
            os.killpg(pong.pid, 2)
            pong.wait(10)
    return float(done.stdout.strip())


def graph_without_recording_us(e: Experiment, work: Path) -> float:
    """Plant and controller in lockstep, nobody recording; the plant times its own loop."""
    harness = GraphHarness(work)
    try:
        diagnostics = harness.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
        harness.publish_trajectory(e.reference())
        harness.start_controller("pdf")
        harness.start_plant(**{"fidelity": "high_fidelity", "loop.max_steps": e.steps})

        def loop_wall_s() -> float | None:
            for d in diagnostics:
                for s in d.status:
                    values = {kv.key: kv.value for kv in s.values}
                    if values.get("finished") == "True":
                        return float(values["loop_wall_s"])
            return None
        harness.wait_for(lambda: loop_wall_s() is not None, 600, "the plant to finish")
        return loop_wall_s() / (e.steps - 1) * 1e6
    finally:
        harness.close()


def writer_messages_per_s(count: int, work: Path) -> float:
    m = PlatformMeasurement(0, [0.0] * 8, [0.0] * 8, [0.0, 0.0])
    state, command, clock = (messages.encode_state(m), messages.encode_command(0, [0.0, 0.0]),
                             messages.clock_cdr(0))
    with BagWriter(work / "writer_bag") as writer:
        channels = [writer.add_topic(t, n) for t, n in (
            (contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
            (contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState"),
            (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock"))]
        start = time.perf_counter()
        for k in range(count // 3):
            for channel, payload in zip(channels, (state, command, clock), strict=True):
                writer.write(channel, payload, k * 1_000_000)
        return count / (time.perf_counter() - start)


def plant_alone_us(fidelity: str, periods: int = 5000) -> float:
    """The machine's cost per 1 ms period, sliding back and forth (friction kinks included)."""
    machine = PlantConfig(fidelity=fidelity).build_machine()
    machine.reset()
    forces = 3.0 * np.cos(2 * np.pi * np.arange(periods) / 400.0)  # 0..7 mm at 2.5 Hz
    start = time.perf_counter()
    for f in forces:
        machine.advance(np.array([f, f]))
    return (time.perf_counter() - start) / periods * 1e6


def matvec_us(count: int = 20000) -> float:
    """A bare 16x16 numpy matrix-vector product: the baseline of the plant's cost."""
    a, x = np.eye(16), np.ones(16)
    start = time.perf_counter()
    for _ in range(count):
        x = a @ x
    return (time.perf_counter() - start) / count * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="make bench", description=__doc__.split("\n")[0])
    p.add_argument("--results", default="results")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    args = p.parse_args(argv)
    e = experiment(args.seconds)
    out: dict = {"steps": e.steps, "period_s": e.period_s}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        print("(a) bare rclpy ping-pong ...", flush=True)
        out["a_pingpong_us"] = pingpong_us(e.steps)
        print("(b) graph without recording ...", flush=True)
        out["b_graph_us"] = graph_without_recording_us(e, work / "norec")
        print("(b) graph with recording ...", flush=True)
        recorded = run_experiment(e, work / "bag", options=RunOptions(show_progress=True))
        out["b_graph_recording_us"] = recorded.step_cost_s * 1e6
        out["peak_rss_mb"] = recorded.peak_rss_mb
        print("(c) in-process ...", flush=True)
        start = time.perf_counter()
        run_in_process(e)
        out["c_in_process_us"] = (time.perf_counter() - start) / e.steps * 1e6
        print("(c) plant alone ...", flush=True)
        out["matvec_us"] = matvec_us()
        out["plant_alone_us"] = {f: plant_alone_us(f) for f in ("analytical", "high_fidelity")}
        print("(d) bag writer alone ...", flush=True)
        out["d_writer_msgs_per_s"] = writer_messages_per_s(300_000, work)
        print("(e) analysis ...", flush=True)
        start = time.perf_counter()
        load_run(recorded.bag)
        out["e_analysis_s"] = time.perf_counter() - start
    a = out["a_pingpong_us"]
    out["ratios_to_a"] = {"graph": out["b_graph_us"] / a,
                          "graph_recording": out["b_graph_recording_us"] / a}
    step_s = e.period_s
    out["real_time_factors"] = {
        "graph": step_s / (out["b_graph_us"] * 1e-6),
        "graph_recording": step_s / (out["b_graph_recording_us"] * 1e-6),
        "in_process": step_s / (out["c_in_process_us"] * 1e-6),
        **{f"plant_alone_{f}": step_s / (us * 1e-6) for f, us in out["plant_alone_us"].items()},
        "analysis": e.steps * step_s / out["e_analysis_s"]}
    out["writer_headroom"] = out["d_writer_msgs_per_s"] / (3 / (out["b_graph_recording_us"]
                                                                 * 1e-6))
    Path(args.results).mkdir(parents=True, exist_ok=True)
    (Path(args.results) / "bench.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
