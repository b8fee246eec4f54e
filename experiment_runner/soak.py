"""``python -m experiment_runner.soak``: the lockstep graph run for a long time under faults.

Examples::

    python -m experiment_runner.soak --output results/soak               # make soak: 30 min
    python -m experiment_runner.soak --sim-seconds 8 --segment-sim-s 4 --output /tmp/s

The runner (``experiment-runner``, the PDF controller, the analytical plant, a cyclic move)
runs in segments of ``--segment-sim-s`` simulated seconds until ``--sim-seconds`` are
recorded. While a segment runs, this script throws faults at random moments (seeded: the
same seed, the same sequence): live gain sets, valid and invalid, through the controller's
parameter service; servo off then on, an emergency stop, an alarm reset, through the plant's
services; the controller SIGSTOPped and SIGCONTed within its watchdog and beyond it; the
controller killed. Each fault is announced first on /diagnostics (an OK status named
"soak: <kind> #<n>", so the bag holds it) and logged. A fault that ends the run (an emergency
stop, a stop beyond the watchdog, a kill, an alarm the servo-off left) ends the segment, and
the next starts from the first bag's configuration with ``--repeat``.

At the end every bag is checked: read through rosbags with warnings as errors, log time
never decreasing in file order, every step present by its stamps or, for a segment a fault
ended, missing only after the step it ended at, and every fault thrown while its segment
recorded found in its /diagnostics. The runner's resident memory is sampled through each
segment. The summary (stdout, and summary.json in --output) gives the simulated time, the
faults by kind, the steps lost and the memory growth; exit 0 if every check passed, else 1.
"""
import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from experiment_runner.bag.checks import log_time_decreases
from experiment_runner.bag.gaps import step_report
from experiment_runner.bag.reader import bag_info, iter_messages
from experiment_runner.processes import DomainLease, memory_mb
from experiment_runner.testing import pids_mentioning
from platform_sim import contract, messages
from platform_sim.node_main import BackgroundSpin

CONTROLLER_NODE = "/pdf_controller"
WATCHDOG_S = 3.0  # the plant's loop.command_timeout_s (its default)
# kind -> (weight, ends the run)
FAULTS = {
    "gain_set_valid": (4, False),
    "gain_set_invalid": (4, False),
    "servo_off_on": (1, False),
    "sigstop_within_watchdog": (2, False),
    "alarm_reset": (1, False),
    "emergency_stop": (0.5, True),
    "sigstop_beyond_watchdog": (0.5, True),
    "controller_killed": (0.5, True),
}


@dataclass
class Fault:
    number: int
    kind: str
    segment: str
    wall_s: float
    result: str = ""
    step: int = -1  # the latest step on /clock when it was announced


@dataclass
class Segment:
    name: str
    returncode: int | None = None
    reason: str = ""
    rss_mb: list = field(default_factory=list)  # the runner's, sampled through the segment


class Probe:
    """This script's node in the segment's domain: service clients and a /diagnostics
    publisher."""

    def __init__(self, domain: int):
        self.context = rclpy.Context()
        # rclpy's own SIGINT handler would only shut this context down: Ctrl-C must stop the
        # soak (the running segment's runner is then stopped by PID, its bag closed).
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("soak_probe", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.step = -1  # the latest step seen on /clock
        self.node.create_subscription(Clock, contract.CLOCK_TOPIC, self._on_clock,
                                      QoSProfile(depth=10,
                                                 reliability=ReliabilityPolicy.BEST_EFFORT))
        self.diagnostics = self.node.create_publisher(
            DiagnosticArray, contract.DIAGNOSTICS_TOPIC,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.clients = {
            "servo_on": self.node.create_client(SetBool, "/platform/servo_on"),
            "emergency_stop": self.node.create_client(Trigger, "/platform/emergency_stop"),
            "reset_alarm": self.node.create_client(Trigger, "/platform/reset_alarm"),
            "set_parameters": self.node.create_client(
                SetParameters, f"{CONTROLLER_NODE}/set_parameters"),
        }

    def _on_clock(self, msg: Clock) -> None:
        self.step = (msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) // 1_000_000

    def start(self) -> None:
        self.spin = BackgroundSpin(self.executor, self.node, "soak-probe")
        self.spin.start()

    def matched(self) -> bool:
        """The announcements reach the recorder (and the controller, the other reader)."""
        return self.diagnostics.get_subscription_count() >= 2

    def announce(self, fault: Fault) -> None:
        status = messages.status(f"soak: {fault.kind} #{fault.number}", "soak", "OK",
                                 "fault thrown", {"fault": fault.kind, "number": fault.number})
        self.diagnostics.publish(messages.diagnostics_message(0, [status]))

    def call(self, name: str, request, timeout_s: float = 5.0) -> str:
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=timeout_s):
            return f"{name}: no service within {timeout_s:g} s"
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < deadline:  # spun in the background
            time.sleep(0.005)
        if not future.done():
            return f"{name}: no answer within {timeout_s:g} s"
        response = future.result()
        if hasattr(response, "results"):
            return "; ".join(("ok" if r.successful else f"refused: {r.reason}")
                             for r in response.results)
        return f"{'ok' if response.success else 'refused'}: {response.message}"

    def set_parameters(self, values: dict) -> str:
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.call("set_parameters", request)

    def close(self) -> None:
        self.spin.stop()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def controller_pid(output: Path) -> int | None:
    for pid in pids_mentioning(str(output)):
        try:
            if "controller.yaml" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(
                    errors="replace"):
                return pid
        except OSError:
            continue
    return None


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def throw(kind: str, probe: Probe, output: Path, runner: subprocess.Popen,
          rng: random.Random) -> str:
    """Throw one fault; what came of it, in words."""
    if kind == "gain_set_valid":
        return probe.set_parameters({"force_limit_n": rng.choice([250.0, 280.0, 300.0])})
    if kind == "gain_set_invalid":
        return probe.set_parameters({"following_error_limit_m": -1.0})
    if kind == "servo_off_on":
        off = probe.call("servo_on", SetBool.Request(data=False))
        _wait_or_exit(runner, 0.2)
        return f"off {off}; on {probe.call('servo_on', SetBool.Request(data=True))}"
    if kind == "alarm_reset":
        return probe.call("reset_alarm", Trigger.Request())
    if kind == "emergency_stop":
        return probe.call("emergency_stop", Trigger.Request())
    pid = controller_pid(output)
    if pid is None:
        return "no controller process"
    if kind == "controller_killed":
        os.kill(pid, signal.SIGKILL)
        return f"SIGKILL {pid}"
    held = rng.uniform(0.2, 0.5 * WATCHDOG_S) if kind == "sigstop_within_watchdog" \
        else WATCHDOG_S + rng.uniform(1.0, 2.0)
    os.kill(pid, signal.SIGSTOP)
    try:
        _wait_or_exit(runner, held)
    finally:
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
    return f"SIGSTOP {pid} for {held:.2f} s"


def _wait_or_exit(runner: subprocess.Popen, seconds: float) -> None:
    """Wait ``seconds``, or less if the runner exits."""
    try:
        runner.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        pass


def segment_args(args, name: str, first_bag: Path | None, domain: int) -> list[str]:
    command = [str(Path(sys.executable).with_name("experiment-runner")), "--quiet",
               "--name", name, "--output", str(args.output), "--domain", str(domain)]
    if first_bag is not None:
        return command + ["--repeat", str(first_bag)]
    cycles = max(1, round(args.segment_sim_s))
    return command + ["--controller", "pdf", "--set", "plant.fidelity=analytical",
                      "--set", "trajectory.profile=cyclic",
                      "--set", "trajectory.cycle_period_s=0.8",
                      "--set", f"trajectory.cycles={cycles}",
                      "--set", "trajectory.amplitude_m=0.02"]


def _start_segment(args, name: str, first_bag: Path | None
                   ) -> tuple[subprocess.Popen, Probe]:
    """The segment's runner in a domain free when leased, and the probe there. The domain is
    passed to the runner, which leases it again: another run may take it in between (the
    runner then exits at once with "no free ROS domain"), so that is tried again."""
    for _ in range(10):
        with DomainLease() as lease:
            domain = lease.domain_id
        probe = Probe(domain)
        runner = subprocess.Popen(segment_args(args, name, first_bag, domain), text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  start_new_session=True)
        probe.start()
        deadline = time.monotonic() + 60
        while not probe.matched() and runner.poll() is None and time.monotonic() < deadline:
            _wait_or_exit(runner, 0.05)
        if runner.poll() is None or runner.returncode == 0:
            return runner, probe
        _, err = runner.communicate()
        probe.close()
        if "no free ROS domain" not in err:
            raise RuntimeError(f"{name}: the runner did not start: {err.strip()}")
    raise RuntimeError(f"{name}: no free ROS domain in 10 tries")


def run_segment(args, index: int, first_bag: Path | None, rng: random.Random,
                faults: list[Fault], started: float) -> Segment:
    name = f"segment_{index:03d}"
    segment = Segment(name)
    runner, probe = _start_segment(args, name, first_bag)
    try:
        while runner.poll() is None:
            _wait_or_exit(runner, rng.expovariate(1.0 / args.mean_fault_interval_s))
            sample = rss_mb(runner.pid)
            if sample is not None:
                segment.rss_mb.append(round(sample, 1))
            if runner.poll() is not None:
                break
            kind = rng.choices(list(FAULTS), weights=[w for w, _ in FAULTS.values()])[0]
            fault = Fault(len(faults) + 1, kind, name, round(time.monotonic() - started, 3))
            faults.append(fault)
            fault.step = probe.step
            probe.announce(fault)
            fault.result = throw(kind, probe, args.output, runner, rng)
            if FAULTS[kind][1]:  # the run ends: nothing more is thrown at it
                _wait_or_exit(runner, 60)
    finally:
        probe.close()
        if runner.poll() is None:
            runner.send_signal(signal.SIGINT)
        try:
            out, err = runner.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            runner.kill()
            out, err = runner.communicate()
    segment.returncode = runner.returncode
    segment.reason = err.strip().splitlines()[-1] if err.strip() else ""
    return segment


def check_segment(args, segment: Segment, faults: list[Fault]) -> tuple[dict, list[str]]:
    """The segment's bag against every check; its figures and its problems."""
    bag = args.output / "bags" / segment.name
    problems = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            with AnyReader([bag]) as reader:
                read = sum(1 for _ in reader.messages())
        except Exception as exc:  # noqa: BLE001 - any refusal of a strict reader is a finding
            problems.append(f"{segment.name}: rosbags: {type(exc).__name__}: {exc}")
            read = None
        info = bag_info(bag)
    if read is not None and read != info["message_count"]:
        problems.append(f"{segment.name}: rosbags read {read} of {info['message_count']}")
    problems += [f"{segment.name}: {d}" for d in log_time_decreases(bag)]
    report = step_report(bag)
    recorded = report.present.get(contract.STATE_TOPIC, 0) if report else 0
    ended_by = [f for f in faults if f.segment == segment.name and FAULTS[f.kind][1]]
    lost = 0
    for gap in report.gaps if report else ():
        is_tail = gap.last_step == report.expected_steps - 1
        if is_tail and (segment.returncode != 0) and (ended_by or segment.reason):
            continue  # the steps after the run ended, explained by its reason
        lost += gap.count
        problems.append(f"{segment.name}: unexplained gap: {gap}")
    names = set()
    for item in iter_messages(bag, [contract.DIAGNOSTICS_TOPIC]):
        names.update(status.name for status in item.message.status)
    for fault in faults:  # those the run outlived by 100 steps (served within a few)
        if fault.segment == segment.name and recorded > fault.step + 100 and \
                f"soak: {fault.kind} #{fault.number}" not in names:
            problems.append(f"{segment.name}: fault #{fault.number} ({fault.kind}) not in the "
                            f"bag's /diagnostics")
    period_s = report.period_ns / 1e9 if report else 0.0
    rss = segment.rss_mb
    warm = rss[min(2, len(rss) - 1):] if rss else []
    return {"segment": segment.name, "returncode": segment.returncode,
            "reason": segment.reason, "steps": recorded, "sim_s": recorded * period_s,
            "steps_lost": lost,
            "rss_mb_first": warm[0] if warm else None, "rss_mb_last": warm[-1] if warm else None,
            "rss_growth_mb": round(warm[-1] - warm[0], 1) if warm else None}, problems


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiment_runner.soak",
                                description=__doc__.split("\n\n")[0].strip("`"),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--output", type=Path, default=Path("results/soak"))
    p.add_argument("--sim-seconds", type=float, default=1800.0,
                   help="simulated time to record in all (default 30 min)")
    p.add_argument("--segment-sim-s", type=float, default=120.0,
                   help="simulated seconds of one run (a fault may end it sooner)")
    p.add_argument("--mean-fault-interval-s", type=float, default=5.0,
                   help="mean wall time between two faults (exponential)")
    p.add_argument("--seed", type=int, default=27)
    p.add_argument("--max-segments", type=int, default=1000)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.output.exists() and any(args.output.iterdir()):
        print(f"soak: {args.output} exists and is not empty", file=sys.stderr)
        return 2
    args.output.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    faults: list[Fault] = []
    segments: list[Segment] = []
    results, problems = [], []
    started = time.monotonic()
    simulated = 0.0
    first_bag = None
    while simulated < args.sim_seconds and len(segments) < args.max_segments:
        try:
            segment = run_segment(args, len(segments), first_bag, rng, faults, started)
        except RuntimeError as exc:
            problems.append(str(exc))
            break
        except KeyboardInterrupt:  # the segment's runner was stopped; the rest is reported
            problems.append(f"interrupted in segment {len(segments)}")
            break
        segments.append(segment)
        bag = args.output / "bags" / segment.name
        if not bag.is_dir():
            problems.append(f"{segment.name}: no bag ({segment.reason})")
            break
        first_bag = first_bag or bag
        result, found = check_segment(args, segment, faults)
        results.append(result)
        problems += found
        simulated += result["sim_s"]
        print(f"soak: {segment.name}: {result['steps']} steps, exit {segment.returncode}"
              f"{': ' + segment.reason if segment.reason else ''}", flush=True)
    growth = [r["rss_growth_mb"] for r in results if r["rss_growth_mb"] is not None]
    summary = {
        "seed": args.seed, "simulated_s": round(simulated, 3),
        "simulated_h": round(simulated / 3600, 4), "wall_s": round(time.monotonic() - started, 1),
        "segments": len(segments), "faults": len(faults),
        "faults_by_kind": dict(Counter(f.kind for f in faults)),
        "steps_lost": sum(r["steps_lost"] for r in results),
        "runner_rss_growth_mb_max": max(growth, default=None),
        "host_rss_mb": round(memory_mb("VmHWM"), 1),
        "problems": problems, "segment_results": results,
        "fault_log": [asdict(f) for f in faults],
    }
    (args.output / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items()
                      if k not in ("segment_results", "fault_log")}, indent=2))
    return 0 if not problems and simulated >= args.sim_seconds else 1


if __name__ == "__main__":
    raise SystemExit(main())
