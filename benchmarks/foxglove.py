"""What a connected Foxglove client costs the recorded lockstep run, per step.

Each round, separate runs first, interleaved (the machine's speed drifts): the runner alone;
with its in-process bridge (``--foxglove``, fed from the plant's tap) and one client subscribed
to every channel; with a standalone ``foxglove-bridge`` process (a best-effort DDS reader of
the per-step topics while watched) and one client; with only that bridge's DDS side
(``benchmarks.dds_reader``: no server, no client). The client is a process of its own, as
Foxglove would be. Ratios are each round's against its own run without a bridge (goal: at
most 1.10). A loaded host's speed drifts between runs by more than that, so each round then
makes one run per bridge and client kind where the client connects for a second, leaves for
a second, and again (``paired_client_ratio``): each connected second's step time over the
unconnected ones either side. The kinds: ``decoding`` (``ProtocolClient``, which decodes
every frame in Python, on every channel), ``draining`` (``DrainingClient``, which only drains
its socket, on every channel: the bridge's own cost to the host, as with a Foxglove on another
machine) and ``layout`` (a DrainingClient on the topics the shipped layout reads, as Foxglove
with it). The standalone bridge reads a per-step topic from DDS only while a client watches
it, so its pairs hold that reader's cost too. Beside them, the bridge's own work per step (the
three relays the plant's tap makes) with and without a client: the part of the ratio the noise
of a loaded host cannot hide.

``python -m benchmarks.foxglove --seconds 10 --rounds 3`` runs it alone; ``make bench`` runs it
as part of benchmarks.run.
"""
import argparse
import base64
import contextlib
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Collection, Iterator
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from experiment_runner.experiment import Experiment
from experiment_runner.foxglove_bridge import PER_STEP_TOPICS, FoxgloveBridge, free_port
from experiment_runner.foxglove_client import SUBPROTOCOLS
from experiment_runner.foxglove_layout import layout_topics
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


@contextlib.contextmanager
def standalone_bridge(port: int) -> Iterator[int]:
    """A ``foxglove_bridge`` process serving ``port`` in a domain of its own, until the block
    ends; yields that domain, for the run."""
    with DomainLease() as lease:
        domain = lease.domain_id
    with_own_prefix(os.environ)
    executable = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner"
    bridge = subprocess.Popen([str(executable / "foxglove_bridge"), "--port", str(port)],
                              env=graph_environment(domain))
    try:
        yield domain
    finally:
        _stop(bridge)


def standalone_bridge_us(e: Experiment, work: Path) -> tuple[float, int]:
    port = free_port()
    client = None
    try:
        with standalone_bridge(port) as domain:
            client = _client(port)
            cost = _run_us(e, work, domain_id=domain)
    finally:
        received = client.communicate(timeout=30)[0] if client else ""  # ends with the server
    return cost, int(received.strip() or 0)


def dds_reader_us(e: Experiment, work: Path) -> float:
    """The run with one more reader of the per-step topics and nothing else
    (benchmarks.dds_reader): the part of the standalone bridge's cost that is DDS's."""
    with DomainLease() as lease:
        domain = lease.domain_id
    reader = subprocess.Popen([sys.executable, "-m", "benchmarks.dds_reader"],
                              env=graph_environment(domain))
    try:
        time.sleep(2)  # up before the run, as the bridge is
        return _run_us(e, work, domain_id=domain)
    finally:
        _stop(reader)


WINDOW_S = 1.0
CLIENT_KINDS = ("decoding", "draining", "layout")
BRIDGES = ("in_process", "standalone")
EDGE_S = 0.1  # left out at both ends of a window: connecting, leaving, the 50 ms sampling


class DrainingClient:
    """A foxglove.websocket.v1 client on a bare socket that subscribes to every channel, then
    only drains the socket: the bridge's whole cost to this host (the server, its sender, the
    loopback TCP) without a client's own per-message work, as with a Foxglove running on
    another machine. ``ProtocolClient`` is the client that decodes every frame, in Python."""

    def __init__(self, port: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: "
                           f"{', '.join(SUBPROTOCOLS)}\r\n\r\n").encode())
        self._buffer = b""
        while b"\r\n\r\n" not in self._buffer:
            self._read()
        head, self._buffer = self._buffer.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise OSError(f"no WebSocket upgrade: {head[:80]!r}")
        self.bytes = 0

    def _read(self) -> None:
        chunk = self.sock.recv(1 << 16)
        if not chunk:
            raise ConnectionError("the server closed the connection")
        self._buffer += chunk

    def _frame(self) -> tuple[int, bytes]:
        """The next server frame (unmasked, as servers send them): (opcode, payload)."""
        while len(self._buffer) < 2:
            self._read()
        opcode, length = self._buffer[0] & 0x0F, self._buffer[1] & 0x7F
        header = 2 + {126: 2, 127: 8}.get(length, 0)
        while len(self._buffer) < header:
            self._read()
        if length >= 126:
            length = int.from_bytes(self._buffer[2:header], "big")
        while len(self._buffer) < header + length:
            self._read()
        payload = self._buffer[header:header + length]
        self._buffer = self._buffer[header + length:]
        return opcode, payload

    def subscribe(self, topics: Collection[str] | None = None, timeout_s: float = 10.0) -> None:
        """To the channels of ``topics`` (all channels if None) once they are advertised."""
        deadline = time.monotonic() + timeout_s
        channels: list[int] = []
        while not channels:
            if time.monotonic() > deadline:
                raise TimeoutError("no channels advertised")
            opcode, payload = self._frame()
            if opcode == 0x1 and (message := json.loads(payload))["op"] == "advertise":
                channels = [c["id"] for c in message["channels"]
                            if topics is None or c["topic"] in topics]
        self._send(0x1, json.dumps({"op": "subscribe", "subscriptions": [
            {"id": k, "channelId": c} for k, c in enumerate(channels)]}).encode())

    def _send(self, opcode: int, payload: bytes) -> None:
        """One final frame, masked as a client's must be."""
        mask = os.urandom(4)
        masked = bytes(b ^ mask[k % 4] for k, b in enumerate(payload))
        length = (bytes([0x80 | len(payload)]) if len(payload) < 126
                  else bytes([0x80 | 126]) + len(payload).to_bytes(2, "big"))
        self.sock.sendall(bytes([0x80 | opcode]) + length + mask + masked)

    def drain_until(self, end: float) -> None:
        buffer = bytearray(1 << 20)
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                received = self.sock.recv_into(buffer)
            except TimeoutError:
                return
            if not received:
                raise ConnectionError("the server closed the connection")
            self.bytes += received

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._send(0x8, (1000).to_bytes(2, "big"))  # a normal closure
        self.sock.close()


def shipped_layout_topics() -> set[str]:
    """What Foxglove with the installed layout (servo.json) subscribes to."""
    layout = Path(get_package_share_directory("experiment_runner")) / "foxglove/servo.json"
    return layout_topics(json.loads(layout.read_text()))


def alternating_client(port: int, window_s: float, kind: str) -> dict:
    """Connect, subscribe and read for ``window_s``, leave for as long, and again, until the
    server goes: the (connected, left) monotonic times of each stay. ``kind``: ``decoding``
    (a ProtocolClient on every channel), ``draining`` (a DrainingClient on every channel) or
    ``layout`` (a DrainingClient on the shipped layout's topics, as Foxglove with it). A stay
    that fails on a slow host (a handshake or the advertisement late) is left out, and the
    next one tried."""
    from websockets.exceptions import ConnectionClosed

    from experiment_runner.foxglove_client import ProtocolClient
    topics = shipped_layout_topics() if kind == "layout" else None  # None: every channel
    stays, received = [], 0
    up_by = time.monotonic() + 30.0  # for the runner's server to come up
    while True:
        try:
            client = (ProtocolClient(port, timeout_s=0.0) if kind == "decoding"
                      else DrainingClient(port, timeout_s=0.0))
        except ConnectionRefusedError:
            if stays or time.monotonic() > up_by:  # the run is over
                return {"stays": stays, "received": received}
            time.sleep(0.2)
            continue
        except OSError as exc:
            print(f"alternating client: connecting: {exc!r}", file=sys.stderr, flush=True)
            continue
        connected = time.monotonic()
        try:
            if kind == "decoding":
                client.wait_for(lambda c=client: c.channels, 10, "channels")
                for topic in client.channels:
                    client.subscribe(topic)
                while time.monotonic() < connected + window_s:
                    client.pump(connected + window_s - time.monotonic())
                received += sum(len(m) for m in client.messages.values())
            else:
                client.subscribe(topics)
                client.drain_until(connected + window_s)
                received += client.bytes
            stays.append((connected, time.monotonic()))
        except (ConnectionClosed, ConnectionError):  # the server went: the run is over
            return {"stays": stays, "received": received}
        except (AssertionError, OSError) as exc:  # slow: this stay does not count
            print(f"alternating client: a stay failed: {exc!r}", file=sys.stderr, flush=True)
        finally:
            client.close()
        time.sleep(window_s)


def paired_client_ratio(e: Experiment, work: Path, kind: str, bridge: str = "in_process",
                        window_s: float = WINDOW_S) -> dict:
    """One recorded run with a bridge (``in_process`` or a ``standalone`` process), a client
    connected every other window: each connected window's step time over the mean of the
    unconnected ones either side.

    Pairs a second apart in one run see the same host, where separate runs a minute apart
    see its speed drift by up to 50 %. The bridge is there all along; what the in-process one
    costs with no client is ``relay_per_step``'s ``no_client_us``; the standalone one reads
    the per-step topics from DDS only while the client is connected, so its pairs hold that
    reader's cost too."""
    port = free_port()
    samples: list[tuple[float, int]] = []
    options = {"foxglove_port": port} if bridge == "in_process" else {}
    with contextlib.ExitStack() as stack:
        if bridge == "standalone":
            options["domain_id"] = stack.enter_context(standalone_bridge(port))
        client = subprocess.Popen([sys.executable, "-m", "benchmarks.foxglove",
                                   "--alternating-client", str(port), str(window_s), kind],
                                  stdout=subprocess.PIPE, text=True)
        try:
            run_experiment(e, work, options=RunOptions(
                show_progress=False, **options,
                on_progress=lambda done: samples.append((time.monotonic(), done))))
        finally:
            if bridge == "standalone":
                stack.close()  # the server goes: the client's loop ends
            reported = json.loads(client.communicate(timeout=60)[0] or '{"stays": []}')
    stays = reported["stays"]
    times, steps = np.array(samples).T

    def step_us(start: float, end: float) -> float | None:
        inside = np.flatnonzero((times >= start + EDGE_S) & (times <= end - EDGE_S))
        if inside.size < 2 or steps[inside[-1]] == steps[inside[0]] or steps[inside[0]] == 0:
            return None  # not a window of the running loop
        first, last = inside[0], inside[-1]
        return float((times[last] - times[first]) / (steps[last] - steps[first]) * 1e6)

    ratios = []
    for (start, end), before, after in zip(stays[1:-1], stays[:-2], stays[2:], strict=True):
        connected, apart = step_us(start, end), [step_us(before[1], start),
                                                 step_us(end, after[0])]
        if connected is not None and None not in apart:
            ratios.append(connected / float(np.mean(apart)))
    return {"pairs": len(ratios), "ratios": ratios, "received": reported.get("received"),
            "ratio": float(np.median(ratios)) if ratios else None}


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


def _frame_bytes(cdr: bytes) -> int:
    """A message's bytes on the wire: WebSocket header, opcode, subscription, log time, CDR."""
    payload = 1 + 4 + 8 + len(cdr)
    return payload + (2 if payload < 126 else 4 if payload < 1 << 16 else 10)


def gate_cost_per_message(steps: int = 20_000, period_s: float = 0.0) -> dict:
    """What the subprotocol gate (experiment_runner.foxglove_gate) costs per message relayed:
    the CPU time of its copying threads over the messages one draining client received through
    it, a step's three per-step messages at a time, as fast as they can be relayed or one step
    every ``period_s`` (a live run's pace: the sender's 20 ms batches, small chunks); and the
    wall time from the first relay to the last byte received, through the gate and straight
    from the SDK's port."""
    m = PlatformMeasurement(0, [0.0] * 8, [0.0] * 8, [0.0, 0.0])
    step = ((contract.CLOCK_TOPIC, messages.clock_cdr(0)),
            (contract.STATE_TOPIC, messages.encode_state(m)),
            (contract.COMMAND_TOPIC, messages.encode_command(0, [0.0, 0.0])))
    expected = steps * sum(_frame_bytes(cdr) for _, cdr in step)
    out = {"messages": 3 * steps, "period_s": period_s,
           "message_bytes": [len(cdr) for _, cdr in step]}
    bridge = FoxgloveBridge(PER_STEP_TOPICS, free_port(), backlog=4 * steps)  # none dropped
    try:
        for path, port in (("direct", bridge.server.port), ("gate", bridge.port)):
            client = DrainingClient(port, 10)
            client.subscribe()
            time.sleep(0.5)  # the subscriptions reach the server before the first relay
            cpu_before = bridge.gate.copy_cpu_s
            start = time.perf_counter()
            for k in range(steps):
                for topic, cdr in step:
                    bridge.relay(topic, cdr, k * 1_000_000)
                if period_s:
                    time.sleep(max(0.0, start + (k + 1) * period_s - time.perf_counter()))
            deadline = time.monotonic() + 60
            while client.bytes < expected and time.monotonic() < deadline:
                client.drain_until(time.monotonic() + 0.05)
            out[f"{path}_wall_s"] = time.perf_counter() - start
            out[f"{path}_complete"] = client.bytes >= expected
            client.close()
            if path == "gate":
                deadline = time.monotonic() + 10
                while bridge.gate._open and time.monotonic() < deadline:
                    time.sleep(0.05)
                cpu = bridge.gate.copy_cpu_s - cpu_before
                out["gate_cpu_us_per_message"] = cpu / (3 * steps) * 1e6
                out["gate_cpu_us_per_step"] = cpu / steps * 1e6
    finally:
        bridge.close()
    return out


def cpu_s() -> float:
    """CPU seconds of this process (every thread: the hosted plant, the in-process bridge)
    and of its children that have ended (controller, bridge process, client, reader)."""
    own, children = (resource.getrusage(who) for who in (resource.RUSAGE_SELF,
                                                          resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def bench(e: Experiment, work: Path, rounds: int) -> dict:
    """The runner's cost per step with a client on either bridge, each round: separate runs
    without a bridge, with each bridge and a decoding client, and with the standalone
    bridge's DDS side alone (the wall time of a step, and the CPU time all the run's processes
    spent per step, start-up included, which a loaded host's scheduling blurs less); then the
    paired measure for every bridge and client kind (``paired_client_ratio``)."""
    rows = []

    def measured(run, *args) -> tuple[float, float]:
        before = cpu_s()
        result = run(*args)
        return result, (cpu_s() - before) / e.steps * 1e6

    for r in range(rounds):
        print(f"foxglove round {r + 1}/{rounds}: without, in-process, standalone bridge, DDS"
              " reader, then paired runs ...", flush=True)
        without, without_cpu = measured(_run_us, e, work / f"fox_none{r}")
        (in_process, in_process_messages), in_process_cpu = measured(
            in_process_bridge_us, e, work / f"fox_in{r}")
        (standalone, standalone_messages), standalone_cpu = measured(
            standalone_bridge_us, e, work / f"fox_alone{r}")
        polled = dds_reader_us(e, work / f"fox_polled{r}")
        paired = paired_round(e, work / f"fox_paired{r}")
        rows.append({"paired": paired, "without_us": without, "in_process_us": in_process,
                     "standalone_us": standalone, "in_process_ratio": in_process / without,
                     "standalone_ratio": standalone / without,
                     "dds_reader_polled_ratio": polled / without,
                     "without_cpu_us": without_cpu, "in_process_cpu_us": in_process_cpu,
                     "standalone_cpu_us": standalone_cpu,
                     "in_process_cpu_ratio": in_process_cpu / without_cpu,
                     "standalone_cpu_ratio": standalone_cpu / without_cpu,
                     "client_messages": {"in_process": in_process_messages,
                                         "standalone": standalone_messages}})
    medians = {key: float(np.median([row[key] for row in rows])) for key in (
        "without_us", "in_process_us", "standalone_us", "in_process_ratio", "standalone_ratio",
        "dds_reader_polled_ratio", "without_cpu_us", "in_process_cpu_us", "standalone_cpu_us",
        "in_process_cpu_ratio", "standalone_cpu_ratio")}
    return {"rounds": rows, "relay_per_step": relay_us_per_step(),
            "gate_per_message": gate_cost_per_message(),
            "gate_per_message_paced": gate_cost_per_message(3000, 0.001), **medians,
            "paired_client_ratio": pooled_pairs([row["paired"] for row in rows])}


def paired_round(e: Experiment, work: Path) -> dict:
    """``paired_client_ratio`` for every bridge and client kind, keyed ``bridge/kind``."""
    return {f"{bridge}/{kind}": paired_client_ratio(e, work / f"{bridge}_{kind}", kind, bridge)
            for bridge in BRIDGES for kind in CLIENT_KINDS}


def pooled_pairs(runs: list[dict]) -> dict:
    """Per bridge and client kind, the pairs of every round pooled: count, median, quartiles,
    range (None where a slow host let no pair through)."""
    pooled = {}
    for key in runs[0]:
        ratios = [x for run in runs for x in run[key]["ratios"]]
        pooled[key] = {"pairs": len(ratios), "median": float(np.median(ratios)) if ratios
                       else None,
                       "quartiles": np.percentile(ratios, [25, 75]).tolist() if ratios else None,
                       "range": [min(ratios), max(ratios)] if ratios else None}
    return pooled


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks.foxglove", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--alternating-client", nargs=3, metavar=("PORT", "WINDOW_S", "KIND"),
                   help="be paired_client_ratio's client (KIND: decoding, draining or "
                        "layout): print its stays as JSON")
    p.add_argument("--gate-only", action="store_true",
                   help="only the subprotocol gate's cost per message")
    p.add_argument("--paired-only", action="store_true",
                   help="only the paired measure, for every bridge and client kind, once "
                        "per round")
    args = p.parse_args(argv)
    if args.alternating_client:
        port, window_s, kind = args.alternating_client
        print(json.dumps(alternating_client(int(port), float(window_s), kind)))
        return 0
    if args.gate_only:
        print(json.dumps({"unpaced": gate_cost_per_message(),
                          "paced_1ms": gate_cost_per_message(3000, 0.001)}, indent=2))
        return 0
    from benchmarks.run import experiment  # (benchmarks.run imports this module)
    with TemporaryDirectory() as tmp:
        if args.paired_only:
            e = experiment(args.seconds)
            runs = [paired_round(e, Path(tmp) / f"round{r}") for r in range(args.rounds)]
            print(json.dumps({"rounds": runs, "pooled": pooled_pairs(runs)}, indent=2))
            return 0
        print(json.dumps(bench(experiment(args.seconds), Path(tmp), args.rounds), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
