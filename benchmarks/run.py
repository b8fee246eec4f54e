"""``make bench``: the cost of each layer, against the bare rclpy limit measured in the same run.

(a) a bare rclpy ping-pong of the graph's per-step messages (the limit of a lockstep step), and
the same with a pong that bypasses rclpy's executor for its state (benchmarks.pingpong);
(b) the lockstep graph's cost per step, high-fidelity plant and PDF at 1 ms, without and with
recording; (c) the same experiment in-process, and one per-step message decoded in our layout
and in a user's; (d) the recorder alone (the plant's tap into the ledger and the bag writer);
(e) the analysis of a recorded 60 s bag, in its own process; the peak memory of every process,
for a 60 s experiment; (f) run-sweep's points per second on 1 and 2 local workers and their
ratio (benchmarks/sweep_throughput.py); and (g) what a connected Foxglove client costs
(benchmarks.foxglove); (h) the start-up: from ``experiment-runner`` to step 0 and each node
started alone to its first answer, as ratios to a bare rclpy node's start (benchmarks.startup).
The machine's load drifts (other jobs, CPU frequency), so (a) and (b) are
measured in interleaved rounds: each round's ratios compare neighbours in time, and the median
over rounds is reported. Printed, and written to results/bench.json.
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
import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from benchmarks import sweep_throughput
from experiment_runner.bag.writer import BagWriter
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.processes import DomainLease, graph_environment
from experiment_runner.recorder import Recorder
from experiment_runner.testing import GraphHarness
from platform_sim import contract, messages
from platform_sim.config import PlantConfig
from platform_sim.contract import PlatformMeasurement


def experiment(seconds: float) -> Experiment:
    return Experiment.from_dict({
        "name": "bench", "controller": "pdf", "plant": {"fidelity": "high_fidelity"},
        "trajectory": {"profile": "cyclic", "cycles": max(1, int(seconds / 1.2)),
                       "duration_s": seconds}})


def pingpong_us(steps: int, pong_mode: str = "pong") -> float:
    """(a); with ``pong_mode="pong-lean"``, the counter-experiment for rclpy's executor cost."""
    with DomainLease() as lease:
        env = graph_environment(lease.domain_id)
        pong = subprocess.Popen([sys.executable, "-m", "benchmarks.pingpong", pong_mode], env=env,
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


def recorder_messages_per_s(steps: int, work: Path) -> float:
    """Per-step messages per second through the plant's tap: ledger, then the zstd bag writer."""
    m = PlatformMeasurement(0, [0.0] * 8, [0.0] * 8, [0.0, 0.0])
    state, clock = messages.encode_state(m), messages.clock_cdr(0)
    command = messages.encode_command(0, [0.0, 0.0])
    with DomainLease() as lease:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        node = rclpy.create_node("bench_recorder", context=context)
        try:
            with BagWriter(work / "recorder_bag") as writer:
                tap = Recorder(node, writer, 1_000_000, on_error=print,
                               on_event=lambda cdr: None).record_step
                start = time.perf_counter()
                for k in range(steps):
                    stamp_ns = k * 1_000_000
                    tap(contract.CLOCK_TOPIC, clock, stamp_ns)
                    tap(contract.STATE_TOPIC, state, stamp_ns)
                    tap(contract.COMMAND_TOPIC, command, stamp_ns)
                return 3 * steps / (time.perf_counter() - start)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)


def analysis(bag: Path) -> dict:
    done = subprocess.run([sys.executable, "-m", "benchmarks.analysis_memory", str(bag)],
                          capture_output=True, text=True, timeout=600, check=True)
    return json.loads(done.stdout)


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


def decode_us(count: int = 20000) -> dict[str, float]:
    """One per-step message decoded: our own layout (the fixed-offset view) and a user's
    (rclpy-serialized, empty frame_id, joints in another order: the full decode)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    n = len(contract.STATE_JOINTS)
    order = list(reversed(range(n)))
    users_state = JointState(name=[contract.STATE_JOINTS[i] for i in order],
                             position=[0.1] * n, velocity=[0.2] * n, effort=[0.0] * n)
    cases = {"command_ours": (messages.decode_command,
                              messages.encode_command(0, np.array([1.0, 2.0]))),
             "command_users": (messages.decode_command, serialize_message(
                 JointState(name=["motor_2", "motor_1"], effort=[2.0, 1.0]))),
             "state_ours": (messages.decode_state, messages.encode_state(PlatformMeasurement(
                 0, np.zeros(n), np.zeros(n), np.zeros(2)))),
             "state_users": (messages.decode_state, serialize_message(users_state))}
    out = {}
    for name, (decode, cdr) in cases.items():
        start = time.perf_counter()
        for _ in range(count):
            decode(cdr)
        out[name] = (time.perf_counter() - start) / count * 1e6
    return out


KIND_SECONDS = 2.0
"""Simulated seconds of each experiment kind of (c)'s table."""


def experiment_kinds() -> dict[str, Experiment]:
    """The in-process runs users make most: the cyclic 30 mm move and a 1 mm step response
    (stick-slip once the platform settles), with either law, on either plant."""
    moves = {"cyclic": {"profile": "cyclic", "amplitude_m": 0.03, "cycles": 1,
                        "duration_s": KIND_SECONDS},
             "step": {"profile": "step", "amplitude_m": 0.001, "start_s": 0.05,
                      "settle_s": KIND_SECONDS - 0.05}}
    return {f"{law} {fidelity} {move}": Experiment.from_dict({
        "name": "bench", "controller": law, "plant": {"fidelity": fidelity},
        "trajectory": trajectory})
        for law in ("pdf", "smc") for fidelity in ("high_fidelity", "analytical")
        for move, trajectory in moves.items()}


def in_process_costs(e: Experiment) -> dict:
    """(c): the in-process step (the 20 s experiment and each kind of ``experiment_kinds``)
    and the plant alone, in us and in 16x16 matvecs timed in the same run."""
    print("(c) in-process and the plant alone ...", flush=True)
    start = time.perf_counter()
    run_in_process(e)
    step_us = (time.perf_counter() - start) / e.steps * 1e6
    kinds = {}
    for name, kind in experiment_kinds().items():
        start = time.perf_counter()
        run_in_process(kind)
        kinds[name] = (time.perf_counter() - start) / kind.steps * 1e6
    matvec = matvec_us()
    plant = {f: plant_alone_us(f) for f in ("analytical", "high_fidelity")}
    return {"c_in_process_us": step_us, "matvec_us": matvec, "plant_alone_us": plant,
            "kinds_us": kinds,
            "in_matvecs": {"in_process": step_us / matvec,
                           **{f"plant_alone_{f}": us / matvec for f, us in plant.items()},
                           **{f"kind {name}": us / matvec for name, us in kinds.items()}}}


def startup(rounds: int) -> dict:
    """(h), in a process of its own: its DDS settings must be the graph's from its first
    participant on (benchmarks/startup.py)."""
    print("(h) start-up ...", flush=True)
    done = subprocess.run([sys.executable, "-m", "benchmarks.startup", str(rounds)],
                          stdout=subprocess.PIPE, text=True, timeout=1800, check=True)
    return json.loads(done.stdout)


def _median(values: list[float]) -> float:
    return float(np.median(values))


def main(argv: list[str] | None = None) -> int:
    from benchmarks import foxglove  # (it imports this module's experiment)
    p = argparse.ArgumentParser(prog="make bench", description=__doc__.split("\n")[0])
    p.add_argument("--results", default="results")
    p.add_argument("--seconds", type=float, default=20.0,
                   help="simulated seconds per run of a round")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds of (a) and (b)")
    p.add_argument("--memory-seconds", type=float, default=60.0,
                   help="simulated seconds of the recorded run for memory and analysis")
    p.add_argument("--in-process-only", action="store_true",
                   help="only (c): the in-process step and the plant alone, in matvecs")
    p.add_argument("--startup-only", action="store_true",
                   help="only (h): the start-up, as ratios to a bare rclpy node's")
    args = p.parse_args(argv)
    e = experiment(args.seconds)
    if args.startup_only:
        print(json.dumps(startup(args.rounds), indent=2))
        return 0
    if args.in_process_only:
        out = in_process_costs(e)
        print(json.dumps(out, indent=2))
        return 0
    rounds: list[dict] = []
    out: dict = {"steps": e.steps, "period_s": e.period_s, "rounds": rounds}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for r in range(args.rounds):
            print(f"round {r + 1}/{args.rounds}: (a) bare ping-pong, (b) graph without and "
                  "with recording ...", flush=True)
            a = pingpong_us(e.steps)
            lean = pingpong_us(e.steps, "pong-lean")
            graph = graph_without_recording_us(e, work / f"norec{r}")
            recorded = run_experiment(e, work / f"bag{r}", options=RunOptions(
                show_progress=False)).step_cost_s * 1e6
            rounds.append({"a_pingpong_us": a, "a_pingpong_lean_pong_ratio": lean / a,
                           "b_graph_us": graph,
                           "b_graph_recording_us": recorded,
                           "graph_ratio": graph / a, "graph_recording_ratio": recorded / a})
        for key in ("a_pingpong_us", "b_graph_us", "b_graph_recording_us"):
            out[key] = _median([r[key] for r in rounds])
        out["ratios_to_a"] = {"lean_pong": _median([r["a_pingpong_lean_pong_ratio"]
                                                    for r in rounds]),
                              "graph": _median([r["graph_ratio"] for r in rounds]),
                              "graph_recording": _median([r["graph_recording_ratio"]
                                                          for r in rounds])}
        long = experiment(args.memory_seconds)
        print(f"(b) {args.memory_seconds:g} s recorded run for memory ...", flush=True)
        long_run = run_experiment(long, work / "long_bag", options=RunOptions(
            show_progress=True))
        out["memory_run"] = {"steps": long.steps, "step_us": long_run.step_cost_s * 1e6,
                             "peak_rss_mb": long_run.peak_rss_mb}
        out.update(in_process_costs(e))
        out["decode_us"] = decode_us()
        print("(d) recorder alone ...", flush=True)
        out["d_recorder_msgs_per_s"] = recorder_messages_per_s(100_000, work)
        print(f"(e) analysis of the {args.memory_seconds:g} s bag ...", flush=True)
        out["e_analysis"] = analysis(long_run.bag)
        print("(f) sweep throughput on 1 and 2 workers ...", flush=True)
        out["f_sweep"] = sweep_throughput.measure()
        out["g_foxglove"] = foxglove.bench(e, work, args.rounds)
        out["h_startup"] = startup(args.rounds)
    step_s = e.period_s
    out["real_time_factors"] = {
        "graph": step_s / (out["b_graph_us"] * 1e-6),
        "graph_recording": step_s / (out["b_graph_recording_us"] * 1e-6),
        "in_process": step_s / (out["c_in_process_us"] * 1e-6),
        **{f"plant_alone_{f}": step_s / (us * 1e-6) for f, us in out["plant_alone_us"].items()},
        "analysis": long.steps * step_s / out["e_analysis"]["analysis_s"]}
    out["recorder_headroom"] = out["d_recorder_msgs_per_s"] / (3 / (out["b_graph_recording_us"]
                                                                     * 1e-6))
    Path(args.results).mkdir(parents=True, exist_ok=True)
    (Path(args.results) / "bench.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
