"""What a connected Foxglove client costs the recorded lockstep run, per step.

Three runs per round, interleaved (the machine's speed drifts): the runner alone; the runner
with its in-process bridge (``--foxglove``, fed from the plant's tap) and one client subscribed
to every channel; the runner with a standalone ``foxglove-bridge`` process (a best-effort DDS
reader of the per-step topics) and one client. The client is a process of its own, as Foxglove
would be. Ratios are each round's against its own run without a bridge; the medians are
reported (goal: at most 1.10). Two counter-experiments split the standalone bridge's cost:
the run with only its DDS side (``benchmarks.dds_reader polled``: no server, no client), and
with a plain rclpy subscriber woken per message instead. Beside them, the bridge's own work per
step (the three relays the plant's tap makes) with and without a client: the part of the ratio
the noise of a loaded host cannot hide.

``python -m benchmarks.foxglove --seconds 10 --rounds 3`` runs it alone; ``make bench`` runs it
as part of benchmarks.run.
"""
import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from ament_index_python.packages import get_package_prefix

from experiment_runner.experiment import Experiment
from experiment_runner.foxglove_bridge import PER_STEP_TOPICS, FoxgloveBridge, free_port
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import DomainLease, graph_environment, with_own_prefix
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement


def _client(port: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "experiment_runner.foxglove_client",
                             str(port)], stdout=subprocess.PIPE, text=True)


def _stop(process: subprocess.Popen) -> str:
    process.send_signal(signal.SIGINT)
    try:
        out, _ = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return out or ""


def _run_us(e: Experiment, bag: Path, **options) -> float:
    return run_experiment(e, bag, options=RunOptions(show_progress=False, **options)
                          ).step_cost_s * 1e6


def in_process_bridge_us(e: Experiment, work: Path) -> tuple[float, int]:
    port = free_port()
    client = _client(port)
    try:
        cost = _run_us(e, work, foxglove_port=port)
    finally:
        received = client.communicate(timeout=30)[0]  # ends when the runner's server goes
    return cost, int(received.strip() or 0)


def standalone_bridge_us(e: Experiment, work: Path) -> tuple[float, int]:
    with DomainLease() as lease:
        domain = lease.domain_id
    port = free_port()
    with_own_prefix(os.environ)
    executable = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner"
    bridge = subprocess.Popen([str(executable / "foxglove_bridge"), "--port", str(port)],
                              env=graph_environment(domain))
    client = _client(port)
    try:
        cost = _run_us(e, work, domain_id=domain)
    finally:
        _stop(bridge)
        received = client.communicate(timeout=30)[0]
    return cost, int(received.strip() or 0)


def dds_reader_us(e: Experiment, work: Path, mode: str) -> float:
    """The run with one more reader of the per-step topics and nothing else
    (benchmarks.dds_reader): the part of the standalone bridge's cost that is DDS's."""
    with DomainLease() as lease:
        domain = lease.domain_id
    reader = subprocess.Popen([sys.executable, "-m", "benchmarks.dds_reader", mode],
                              env=graph_environment(domain))
    try:
        time.sleep(2)  # up before the run, as the bridge is
        return _run_us(e, work, domain_id=domain)
    finally:
        _stop(reader)


def relay_us_per_step(steps: int = 20_000) -> dict:
    """The bridge's own work per step (three relays) with one client subscribed to every
    channel, and without a client: what the tap adds to the plant's process, free of the
    graph's noise."""
    m = PlatformMeasurement(0, [0.0] * 8, [0.0] * 8, [0.0, 0.0])
    step = ((contract.CLOCK_TOPIC, messages.clock_cdr(0)),
            (contract.STATE_TOPIC, messages.encode_state(m)),
            (contract.COMMAND_TOPIC, messages.encode_command(0, [0.0, 0.0])))
    port = free_port()
    bridge = FoxgloveBridge(PER_STEP_TOPICS, port)
    try:
        def timed() -> float:
            relay = bridge.relay
            start = time.perf_counter()
            for k in range(steps):
                for topic, cdr in step:
                    relay(topic, cdr, k * 1_000_000)
            return (time.perf_counter() - start) / steps * 1e6
        alone = timed()
        client = _client(port)
        time.sleep(3)  # connected and subscribed
        connected = timed()
    finally:
        bridge.close()
        client.communicate(timeout=30)
    return {"no_client_us": alone, "one_client_us": connected}


def cpu_s() -> float:
    """CPU seconds of this process (every thread: the hosted plant, the in-process bridge)
    and of its children that have ended (controller, bridge process, client, reader)."""
    own, children = (resource.getrusage(who) for who in (resource.RUSAGE_SELF,
                                                          resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def bench(e: Experiment, work: Path, rounds: int) -> dict:
    """The runner's cost per step without a bridge and with a client on either bridge: the
    wall time of a step, and the CPU time all the run's processes spent per step (start-up
    included), which a loaded host's scheduling does not blur as it blurs the wall time."""
    rows = []

    def measured(run, *args) -> tuple[float, float]:
        before = cpu_s()
        result = run(*args)
        return result, (cpu_s() - before) / e.steps * 1e6

    for r in range(rounds):
        print(f"foxglove round {r + 1}/{rounds}: without, in-process, standalone bridge, DDS"
              " readers ...", flush=True)
        without, without_cpu = measured(_run_us, e, work / f"fox_none{r}")
        (in_process, in_process_messages), in_process_cpu = measured(
            in_process_bridge_us, e, work / f"fox_in{r}")
        (standalone, standalone_messages), standalone_cpu = measured(
            standalone_bridge_us, e, work / f"fox_alone{r}")
        polled = dds_reader_us(e, work / f"fox_polled{r}", "polled")
        callbacks = dds_reader_us(e, work / f"fox_callbacks{r}", "callbacks")
        rows.append({"without_us": without, "in_process_us": in_process,
                     "standalone_us": standalone, "in_process_ratio": in_process / without,
                     "standalone_ratio": standalone / without,
                     "dds_reader_polled_ratio": polled / without,
                     "dds_reader_callbacks_ratio": callbacks / without,
                     "without_cpu_us": without_cpu, "in_process_cpu_us": in_process_cpu,
                     "standalone_cpu_us": standalone_cpu,
                     "in_process_cpu_ratio": in_process_cpu / without_cpu,
                     "standalone_cpu_ratio": standalone_cpu / without_cpu,
                     "client_messages": {"in_process": in_process_messages,
                                         "standalone": standalone_messages}})
    medians = {key: float(np.median([row[key] for row in rows])) for key in (
        "without_us", "in_process_us", "standalone_us", "in_process_ratio", "standalone_ratio",
        "dds_reader_polled_ratio", "dds_reader_callbacks_ratio", "without_cpu_us",
        "in_process_cpu_us", "standalone_cpu_us", "in_process_cpu_ratio",
        "standalone_cpu_ratio")}
    return {"rounds": rows, "relay_per_step": relay_us_per_step(), **medians}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks.foxglove", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    from benchmarks.run import experiment  # (benchmarks.run imports this module)
    with TemporaryDirectory() as tmp:
        print(json.dumps(bench(experiment(args.seconds), Path(tmp), args.rounds), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
