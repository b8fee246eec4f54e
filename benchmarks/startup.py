"""(h) The first second: how long until a run's step 0 is answered, and until each node started
alone answers, as ratios to a bare rclpy node's start measured in the same rounds.

The bare node: ``python -c`` that imports rclpy, initialises, creates one node (the child reports
its own parts: interpreter, import, init, node). The runner: ``experiment-runner`` on a 0.25 s
move, its own start-up line (experiment_runner.graph.StartUp: interpreter and imports, its
nodes, the controller's start and discovery, the handshake). Each node alone (``ros2 run``'s
executable: plant, pdf, smc) and a bare rclpy echo node, from the process's start until a probe
(already up) has its first answer: the plant's first state, a controller's first command to a
state the probe re-sends every 20 ms (with the reference latched). Also the import of
scipy.signal alone, which both the runner and the PDF pay (servo_controller/laws/pdf.py). In a
process of its own (``python -m benchmarks.startup``), so that its DDS settings are the graph's
from its first participant. Medians over the rounds.
"""
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiment_runner.processes import (
    DomainLease,
    NodeProcess,
    graph_environment,
    start_node,
    stop_all,
)
from platform_sim.dds import use_discovery_profile

use_discovery_profile()  # before rclpy: the probe's participant is the graph's kind
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from experiment_runner.graph import StartUp  # noqa: E402
from experiment_runner.testing import LATCHED_QOS  # noqa: E402
from experiment_runner.trajectories import TrajectorySpec, sample  # noqa: E402
from platform_sim import contract, messages  # noqa: E402
from platform_sim.contract import PlatformMeasurement  # noqa: E402
from platform_sim.loop_entities import PER_STEP_QOS  # noqa: E402
from servo_controller.trajectory_layout import trajectory_cdr  # noqa: E402

BARE = """import time; t0 = time.monotonic()
import rclpy; t1 = time.monotonic()
rclpy.init(); t2 = time.monotonic()
node = rclpy.create_node("bare"); t3 = time.monotonic()
print(t0, t1, t2, t3, flush=True)
node.destroy_node(); rclpy.shutdown()
"""
ECHO = """import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bare_echo")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "/servo/command", qos)
def answer(state):
    pub.publish(JointState(header=state.header, name=["motor_1", "motor_2"], effort=[0.0, 0.0]))
node.create_subscription(JointState, "/platform/state", answer, qos)
rclpy.spin(node)
"""
MOVE = ["--set", "trajectory.cycles=1", "--set", "trajectory.cycle_period_s=0.2",
        "--set", "trajectory.amplitude_m=0.002"]


def bare_start_s(env: dict) -> dict:
    """Popen to the bare node created; its parts as the child timed them."""
    started = time.monotonic()
    out = subprocess.run([sys.executable, "-c", BARE], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    t0, t1, t2, t3 = map(float, out.split())
    return {"total_s": t3 - started, "interpreter_s": t0 - started, "import_rclpy_s": t1 - t0,
            "init_s": t2 - t1, "node_s": t3 - t2}


def runner_step0(work: Path) -> dict:
    """``experiment-runner`` as a user types it: its start-up line, read back."""
    done = subprocess.run([str(Path(sys.prefix) / "bin/experiment-runner"), "--controller",
                           "pdf", *MOVE, "--output", str(work)], capture_output=True,
                          text=True, timeout=300)
    found = StartUp.LINE.search(done.stderr)
    if found is None:
        raise RuntimeError(f"no start-up line from the runner: {done.stderr[-500:]}")
    return dict(zip(("process_s", *StartUp.PARTS), map(float, found.groups()), strict=True))


def scipy_signal_import_s() -> float:
    code = "import time; t = time.monotonic(); import scipy.signal; print(time.monotonic() - t)"
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                timeout=120, check=True).stdout)


class Probe:
    """A node already up in the graph's domain: publishes the reference and states, takes the
    answers."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("startup_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reference = self.node.create_publisher(JointTrajectory, contract.TRAJECTORY_TOPIC,
                                               LATCHED_QOS)
        reference.publish(trajectory_cdr(sample(TrajectorySpec(profile="hold",
                                                               duration_s=1), 1e-3)))
        self._keep = [reference]
        self.states = self.node.create_publisher(JointState, contract.STATE_TOPIC, PER_STEP_QOS)
        self.stamp_ns = 0  # of the states this probe sends: one of its own per node measured
        # (stamp, arrival): a late message of a node measured before is not the next one's
        self.answers: list[tuple[int, float]] = []
        self.node.create_subscription(JointState, contract.COMMAND_TOPIC, lambda cdr: (
            self.answers.append((messages.decode_command(cdr)[0], time.monotonic()))),
            PER_STEP_QOS, raw=True)
        self.heard: list[tuple[int, float]] = []
        self.node.create_subscription(JointState, contract.STATE_TOPIC, lambda cdr: (
            self.heard.append((messages.decode_state(cdr).time_ns, time.monotonic()))),
            PER_STEP_QOS, raw=True)

    def next_state(self) -> bytes:
        """A state stamped anew (1000 s on: never one a plant sends at its start)."""
        self.stamp_ns += 1_000_000
        n = len(contract.STATE_JOINTS)
        return messages.encode_state(PlatformMeasurement(
            1_000_000_000_000 + self.stamp_ns, np.zeros(n), np.zeros(n), np.zeros(2)))

    def first(self, arrivals: list, send_states: bool, timeout_s: float = 120.0) -> float:
        """time.monotonic() of the first arrival in ``arrivals`` stamped as expected: the state
        this probe re-sends every 20 ms (``send_states``), else a plant's step 0."""
        state = self.next_state()
        stamp_ns = messages.decode_state(state).time_ns if send_states else 0
        deadline, next_state = time.monotonic() + timeout_s, 0.0
        while not (times := [t for s, t in arrivals if s == stamp_ns]):
            now = time.monotonic()
            if now > deadline:
                raise RuntimeError("no answer within the timeout")
            if send_states and now >= next_state:
                self.states.publish(state)
                next_state = now + 0.02
            self.executor.spin_once(timeout_sec=0.005)
        arrivals.clear()
        return times[0]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def node_alone_s(probe: Probe, env: dict, work: Path, name: str, package: str,
                 executable: str, arguments: list[str]) -> float:
    """From the node's process start until the probe has its first answer."""
    started = time.monotonic()
    if package:
        process = start_node(name, package, executable, env, work / "logs", None, arguments)
    else:
        work.mkdir(parents=True, exist_ok=True)
        log = open(work / f"{name}.log", "wb")
        popen = subprocess.Popen([sys.executable, "-c", ECHO], env=env, stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        process = NodeProcess(name, popen, work / f"{name}.log", log)
    try:
        if name == "plant":
            return probe.first(probe.heard, send_states=False) - started
        return probe.first(probe.answers, send_states=True) - started
    finally:
        stop_all([process])


def measure(rounds: int = 3) -> dict:
    rows: dict[str, list] = {k: [] for k in ("bare", "runner", "plant", "pdf", "smc",
                                              "bare_echo", "scipy_signal_import_s")}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for r in range(rounds):
            print(f"(h) start-up, round {r + 1}/{rounds} ...", file=sys.stderr, flush=True)
            with DomainLease() as lease:
                env = graph_environment(lease.domain_id)
                rows["bare"].append(bare_start_s(env))
                probe = Probe(lease.domain_id)
                try:
                    for name, package, executable, args in (
                            ("plant", "platform_sim", "plant",
                             ["--ros-args", "-p", "fidelity:=analytical"]),
                            ("pdf", "servo_controller", "pdf", []),
                            ("smc", "servo_controller", "smc", []),
                            ("bare_echo", "", "", [])):
                        rows[name].append(node_alone_s(probe, env, work / f"{name}{r}", name,
                                                       package, executable, args))
                finally:
                    probe.close()
            rows["runner"].append(runner_step0(work / f"runner{r}"))
            rows["scipy_signal_import_s"].append(scipy_signal_import_s())
    bare = {k: statistics.median(b[k] for b in rows["bare"]) for k in rows["bare"][0]}
    runner = {k: statistics.median(x[k] for x in rows["runner"]) for k in rows["runner"][0]}
    alone = {k: statistics.median(rows[k]) for k in ("plant", "pdf", "smc", "bare_echo")}
    base = bare["total_s"]
    return {"bare_node_s": bare, "runner_step0_s": runner,
            "alone_first_answer_s": alone,
            "scipy_signal_import_s": statistics.median(rows["scipy_signal_import_s"]),
            "ratios_to_bare_node": {"runner_step0": runner["process_s"] / base,
                                    **{f"{k}_alone": v / base for k, v in alone.items()}},
            "rounds": rows}


def main() -> int:
    out = measure(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
