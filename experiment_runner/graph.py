"""One experiment through the real node graph: start, step in lockstep, record, stop.

The runner leases a private ROS domain (localhost-only discovery), starts the plant and the
controller as separate processes exactly as ``ros2 run`` would, publishes the reference and the
configuration (latched), records every step into a bag, and stops everything by PID. Any fault
(a process that dies, an ERROR diagnostic, a gap, no progress) ends the run with the bag closed
and complete up to the fault, and a one-line reason.
"""
import dataclasses
import resource
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.bag.writer import BagWriter
from experiment_runner.experiment import Experiment, configuration_json
from experiment_runner.processes import (
    DomainLease,
    GraphError,
    NodeProcess,
    graph_environment,
    start_node,
    stop_all,
    write_parameters_file,
)
from experiment_runner.recorder import CONFIGURATION_TOPIC, Recorder
from platform_sim import contract
from servo_controller.messages import trajectory_cdr


@dataclass(frozen=True)
class RunOptions:
    window_steps: int = 200  # flow control: steps the plant may run ahead of the recorder
    startup_timeout_s: float = 60.0  # until step 0 is complete in the bag
    progress_timeout_s: float = 10.0  # without a new complete step, once running
    compression: str = "zstd"
    show_progress: bool = True
    domain_id: int | None = None


@dataclass(frozen=True)
class RunResult:
    bag: Path
    steps: int
    wall_s: float  # from the start of the processes to the last step
    loop_s: float  # from the first complete step to the last: the steady loop
    log_dir: Path
    peak_rss_mb: dict  # process name -> peak resident memory (VmHWM), runner included

    @property
    def step_cost_s(self) -> float:
        """Wall time per step of the running loop (start-up excluded)."""
        return self.loop_s / max(self.steps - 1, 1)


class _Progress:
    def __init__(self, name: str, total: int, period_s: float, enabled: bool) -> None:
        self.name, self.total, self.period_s, self.enabled = name, total, period_s, enabled
        self.start = time.monotonic()
        self._last = 0.0

    def show(self, done: int, final: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not final and now - self._last < 1.0):
            return
        self._last = now
        elapsed = max(now - self.start, 1e-9)
        rate = done / elapsed
        left = (self.total - done) / rate if rate > 0 else float("inf")
        print(f"[{self.name}] {done}/{self.total} steps ({100 * done / self.total:5.1f} %), "
              f"{done * self.period_s / elapsed:4.2f}x real time, "
              f"{'done' if final else f'{left:.0f} s left'}", file=sys.stderr, flush=True)


def _diagnostic_errors(cdr: bytes) -> list[str]:
    msg = deserialize_message(cdr, DiagnosticArray)
    return [f"{s.name}: {s.message}" for s in msg.status
            if s.level in (DiagnosticStatus.ERROR, DiagnosticStatus.STALE)]


def run_experiment(experiment: Experiment, bag_dir: Path, log_dir: Path | None = None,
                   options: RunOptions = RunOptions()) -> RunResult:
    """Run ``experiment`` through the graph and record it into the bag folder ``bag_dir``.

    Raises GraphError with a one-line reason if the run does not complete; the bag is closed
    and complete up to that point either way.
    """
    steps = experiment.steps
    loop = dataclasses.replace(experiment.plant.loop, max_steps=steps,
                               recorder_window_steps=options.window_steps)
    experiment = experiment.with_changes(plant=dataclasses.replace(experiment.plant, loop=loop))
    if bag_dir.exists():
        raise GraphError(f"{bag_dir}: exists already; refusing to overwrite a bag")
    log_dir = log_dir or bag_dir.parent / f"{bag_dir.name}.logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    params_dir = Path(tempfile.mkdtemp(prefix="params-", dir=log_dir))
    period_ns = round(experiment.period_s * 1e9)
    with DomainLease(options.domain_id) as lease:
        env = graph_environment(lease.domain_id)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        processes: list[NodeProcess] = []
        node = executor = None
        configuration = configuration_json(experiment)
        writer = BagWriter(bag_dir, compression=options.compression,
                           custom_data={"configuration": configuration})
        try:
            node = rclpy.create_node("experiment_runner", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            outcome: Future = Future()
            progress = _Progress(experiment.name, steps, experiment.period_s,
                                 options.show_progress)

            def end(reason: str = "") -> None:
                """The run's outcome: "" once every step is recorded, else why it stopped."""
                if not outcome.done():
                    outcome.set_result(reason)

            recorder = Recorder(node, writer, period_ns, options.window_steps, end,
                                on_event=lambda cdr: [end(e) for e in _diagnostic_errors(cdr)])
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            node.create_publisher(JointTrajectory, contract.TRAJECTORY_TOPIC, latched).publish(
                trajectory_cdr(experiment.reference()))
            node.create_publisher(String, CONFIGURATION_TOPIC, latched).publish(
                String(data=configuration))

            processes.append(start_node(
                "platform_sim", "platform_sim", "plant", env, log_dir,
                write_parameters_file(params_dir / "plant.yaml", experiment.plant_parameters())))
            package, executable = ((experiment.spec.package, experiment.spec.executable)
                                   if experiment.spec else
                                   (experiment.external_package, experiment.external_executable))
            processes.append(start_node(
                "controller", package, executable, env, log_dir,
                write_parameters_file(params_dir / "controller.yaml",
                                      experiment.controller_ros_parameters())))

            started = time.monotonic()
            last_change = [started, 0]
            first_step = [None]

            def watch() -> None:
                done = recorder.complete_steps
                progress.show(done)
                now = time.monotonic()
                if done != last_change[1]:
                    last_change[:] = [now, done]
                    if first_step[0] is None:
                        first_step[0] = (now, done)
                if done >= steps:
                    end()
                    return
                for p in processes:
                    code = p.exit_code()
                    if code is not None:
                        tail = p.log_tail(2)
                        end(f"{p.name} exited with code {code} at step {done}"
                            f"{': ' + tail if tail else ''}")
                        return
                if done == 0 and now - started > options.startup_timeout_s:
                    end(f"the graph did not come up within {options.startup_timeout_s:g} s "
                         f"(no complete step 0); see {log_dir}")
                elif done and now - last_change[0] > options.progress_timeout_s:
                    end(f"no progress for {options.progress_timeout_s:g} s at step {done}")

            node.create_timer(0.05, watch, clock=Clock(clock_type=ClockType.STEADY_TIME))
            try:
                # Not spin_until_future_complete: in rclpy 7.1 it adds a done callback to the
                # future on every callback it runs, so the runner's memory grew ~200 B a step.
                while not outcome.done():
                    executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                end(f"interrupted at step {recorder.complete_steps}")
            reason = outcome.result()
            progress.show(recorder.complete_steps, final=True)
            done = recorder.complete_steps
        finally:
            writer.close()
            peak_rss_mb = {p.name: p.peak_rss_mb() for p in processes}
            peak_rss_mb["experiment_runner"] = _own_peak_rss_mb()
            stop_all(processes)
            # Destroy the runner's entities now, not when the collector gets to them: its
            # latched reference, configuration and acks would reach the next run leasing
            # this domain.
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    if reason:
        raise GraphError(f"{experiment.name}: {reason} (bag closed with {done} steps: "
                         f"{bag_dir})")
    finished = time.monotonic()
    first_time, first_done = first_step[0]
    return RunResult(bag_dir, done, finished - started,
                     (finished - first_time) * (done - 1) / max(done - first_done, 1), log_dir,
                     peak_rss_mb)


def _own_peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
