"""One experiment through the real node graph: start, step in lockstep, record, stop.

The runner leases a private ROS domain (localhost-only discovery), starts the controller as a
separate process exactly as ``ros2 run`` would, and hosts the plant node and the recorder in its
own process, as a component container would: the recorder takes the per-step bytes from the
plant's tap, so recording adds no DDS traffic to the loop (see experiment_runner.recorder). It
publishes the reference and the configuration (latched), records every step into a bag, and
stops the controller by PID. Any fault (a controller that exits, an ERROR diagnostic, a gap, a
failing callback, no progress) ends the run with the bag closed and complete up to the fault,
and a one-line reason.
"""
import dataclasses
import os
import re
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import LoggingSeverity, set_logger_level
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.bag.reader import CONFIGURATION_TOPIC
from experiment_runner.bag.writer import BagWriter
from experiment_runner.experiment import Experiment, configuration_json
from experiment_runner.processes import (
    DomainLease,
    GraphError,
    NodeProcess,
    graph_environment,
    memory_mb,
    process_age_s,
    start_node,
    stop_all,
    write_parameters_file,
)
from experiment_runner.recorder import Recorder
from platform_sim import contract
from platform_sim.dds import use_discovery_profile
from platform_sim.loop_entities import ServedOutsideExecutors
from platform_sim.node_main import close_nodes, spin_per_step
from platform_sim.plant_node import REJECTIONS, PlantNode, StepTap
from platform_sim.stopping import closing, stop_requested
from servo_controller.trajectory_layout import trajectory_cdr

HOST_PROCESS = "experiment_runner+platform_sim"  # the runner's process, hosting the plant


@dataclass(frozen=True)
class RunOptions:
    startup_timeout_s: float = 60.0  # until step 0 is complete in the bag
    progress_timeout_s: float = 10.0  # without a new complete step, once running
    compression: str = "zstd"
    show_progress: bool = True
    domain_id: int | None = None
    # LOCALHOST: nothing of the run is discoverable from other hosts. SUBNET: a controller on
    # another host (or network namespace) in the same domain can take part.
    discovery_range: str = "LOCALHOST"
    foxglove_port: int | None = None  # a live Foxglove bridge in the runner's process
    # Called with the steps complete in the bag, every 50 ms of wall time of the run.
    on_progress: Callable[[int], None] | None = None


@dataclass(frozen=True)
class RunResult:
    bag: Path
    steps: int
    wall_s: float  # from the graph being up (controller started, plant built) to the last step
    loop_s: float  # the plant's own wall time of steps 1..last: the steady loop
    log_dir: Path
    peak_rss_mb: dict  # process name -> peak resident memory (VmHWM), runner included
    # The start-up, in s: process_s from this process's start to step 0 answered, and its parts
    # (StartUp.PARTS); {} if the run never answered step 0.
    startup_s: dict = field(default_factory=dict)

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


class StartUp:
    """Where the time to step 0 goes, from this process's start: its interpreter and imports,
    its own nodes (the lease, the bag, the recorder, the controller's process started, the
    plant), the controller's start and discovery (until a reader of the states has matched),
    then the handshake (until step 0 is answered)."""

    PARTS = ("imports", "nodes", "controller", "handshake")
    LINE = re.compile(r"step 0 answered ([\d.]+) s after start: imports ([\d.]+) s, nodes "
                      r"([\d.]+) s, controller start and discovery ([\d.]+) s, handshake "
                      r"([\d.]+) s")

    first = [True]  # the process's first run counts its start; later ones start at 0

    def __init__(self) -> None:
        now = time.monotonic()
        self.marks = {"start": now - process_age_s() if self.first[0] else now, "imports": now}
        self.first[0] = False

    def mark(self, part: str, at: float | None = None) -> None:
        self.marks[part] = time.monotonic() if at is None else at

    def seconds(self) -> dict[str, float]:
        times = [self.marks[k] for k in ("start", *self.PARTS)]
        parts = {p: round(b - a, 3) for p, a, b in zip(self.PARTS, times[:-1], times[1:],
                                                        strict=True)}
        return {"process_s": round(times[-1] - times[0], 3), **parts}

    def line(self) -> str:
        """What the runner prints (``LINE`` reads it back: benchmarks/startup.py)."""
        s = self.seconds()
        return (f"step 0 answered {s['process_s']:.2f} s after start: imports "
                f"{s['imports']:.2f} s, nodes {s['nodes']:.2f} s, controller start and "
                f"discovery {s['controller']:.2f} s, handshake {s['handshake']:.2f} s")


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
    loop = dataclasses.replace(experiment.plant.loop, max_steps=steps)
    experiment = experiment.with_changes(plant=dataclasses.replace(experiment.plant, loop=loop))
    startup = StartUp()
    if bag_dir.exists():
        raise GraphError(f"{bag_dir}: exists already; refusing to overwrite a bag")
    log_dir = log_dir or bag_dir.parent / f"{bag_dir.name}.logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    params_dir = Path(tempfile.mkdtemp(prefix="params-", dir=log_dir))
    period_ns = round(experiment.period_s * 1e9)
    with DomainLease(options.domain_id) as lease:
        env = graph_environment(lease.domain_id, discovery_range=options.discovery_range)
        # This process's own nodes (the hosted plant, the recorder's) discover as the graph's.
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = options.discovery_range
        use_discovery_profile()  # (for its first participant, if this is it)
        if options.show_progress:
            print(f"[{experiment.name}] ROS domain {lease.domain_id}; to watch: "
                  f"ROS_DOMAIN_ID={lease.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE="
                  f"{options.discovery_range} ros2 topic echo {contract.STATE_TOPIC}",
                  file=sys.stderr, flush=True)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        processes: list[NodeProcess] = []
        node = plant = executor = bridge = None
        close_error = ""
        configuration = configuration_json(experiment)
        try:
            writer = BagWriter(bag_dir, compression=options.compression,
                               custom_data={"configuration": configuration})
        except OSError as exc:  # a disk too full for the bag's reserve, a read-only one
            raise GraphError(f"{experiment.name}: cannot begin the bag {bag_dir}: "
                             f"{exc.strerror or exc}") from None
        try:
            bridge = _bridge(options.foxglove_port, context)
            node = rclpy.create_node("experiment_runner", context=context,
                                     start_parameter_services=False)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            outcome: Future = Future()
            progress = _Progress(experiment.name, steps, experiment.period_s,
                                 options.show_progress)

            def end(reason: str = "") -> None:
                """The run's outcome: "" once every step is recorded, else why it stopped."""
                if not outcome.done():
                    outcome.set_result(reason)

            lockstep = experiment.plant.loop.lockstep
            recorder = Recorder(node, writer, period_ns, end,
                                on_event=lambda cdr: [end(e) for e in _diagnostic_errors(cdr)],
                                callback_group=ServedOutsideExecutors() if lockstep else None)
            recorder.publish_latched(contract.TRAJECTORY_TOPIC, JointTrajectory,
                                     trajectory_cdr(experiment.reference()))
            recorder.publish_latched(CONFIGURATION_TOPIC, String,
                                     serialize_message(String(data=configuration)))
            package, executable = ((experiment.spec.package, experiment.spec.executable)
                                   if experiment.spec else
                                   (experiment.external_package, experiment.external_executable))
            if experiment.controller != "remote":  # a remote one is started by its user
                processes.append(start_node(
                    "controller", package, executable, env, log_dir,
                    write_parameters_file(params_dir / "controller.yaml",
                                          experiment.controller_ros_parameters())))
            tap = bridge.tee(recorder.record_step)
            plant = _hosted_plant(context, tap, write_parameters_file(
                params_dir / "plant.yaml", experiment.plant_parameters()))
            executor.add_node(plant)
            startup.mark("nodes")

            started = time.monotonic()
            last_change = [started, 0]

            def watch() -> None:
                done = recorder.complete_steps
                if plant.protocol.step and "handshake" not in startup.marks:
                    startup.mark("controller", plant.first_reader_s or plant._loop_started)
                    startup.mark("handshake", plant._loop_started)
                    if options.show_progress:
                        print(f"[{experiment.name}] {startup.line()}", file=sys.stderr,
                              flush=True)
                progress.show(done)
                if options.on_progress is not None:
                    options.on_progress(done)
                now = time.monotonic()
                if done != last_change[1]:
                    last_change[:] = [now, done]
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
                stalled = now - last_change[0] > options.progress_timeout_s
                if stalled and _rejected_commands(plant):
                    # The controller answers, but wrongly: no reason to wait out a slow start.
                    end(f"no progress for {options.progress_timeout_s:g} s at step {done}")
                elif done == 0 and now - started > options.startup_timeout_s:
                    end(f"the graph did not come up within {options.startup_timeout_s:g} s "
                         f"(no complete step 0); see {log_dir}")
                elif done and stalled:
                    end(f"no progress for {options.progress_timeout_s:g} s at step {done}")

            node.create_timer(0.05, watch, clock=Clock(clock_type=ClockType.STEADY_TIME))
            try:
                if lockstep:  # the plant's commands and the recorder's events, as they come
                    spin_per_step(executor, [plant.per_step_subscription, *recorder.subscriptions],
                                  until=outcome.done)
                else:  # the free-running plant's step timer needs the executor
                    # Not spin_until_future_complete: in rclpy 7.1 it adds a done callback to
                    # the future on every callback it runs (the runner's memory grew ~200 B a
                    # step). No timeout either: with one, every wait builds a timer of its own;
                    # the watch timer wakes the loop often enough. A stop signal is taken
                    # between two spins (node_main.spin_until_stopped says why).
                    with closing():
                        while not outcome.done() and not stop_requested():
                            executor.spin_once()
            except (KeyboardInterrupt, ExternalShutdownException):
                end(f"interrupted at step {recorder.complete_steps}")
            except Exception as exc:  # a failing callback (plant, recorder, disk)
                where = _keep_traceback(log_dir / "experiment_runner.traceback",
                                        traceback.format_exc())
                end(f"{type(exc).__name__} at step {recorder.complete_steps}: {exc} ({where})")
            finished = time.monotonic()
            reason = outcome.result()
            rejected = _rejected_commands(plant)
            if reason and rejected:
                counts = ", ".join(f"{k} {n}" for k, n in sorted(rejected.items()))
                reason += (f"; the plant rejected {sum(rejected.values())} commands ({counts}), "
                           f"last: {plant.last_reason}")
            progress.show(recorder.complete_steps, final=True)
            done = recorder.complete_steps
            loop_wall_s = plant.loop_wall_s
        finally:
            with closing():  # a stop signal now takes effect once all is closed
                try:
                    writer.close()
                except OSError as exc:  # the summary did not fit after all
                    close_error = f"the bag could not be closed: {exc.strerror or exc}"
                if bridge is not None:
                    bridge.close()
                peak_rss_mb = {p.name: p.peak_rss_mb() for p in processes}
                peak_rss_mb[HOST_PROCESS] = memory_mb("VmHWM")
                stop_all(processes)
                # Destroy the runner's entities now, not when the collector gets to them: its
                # latched reference and configuration, and a plant still re-sending its
                # state, would reach the next run leasing this domain.
                close_nodes(executor, plant, node, context=context)
    if writer.disk_full is not None:  # the chunk that did not fit is not in the bag
        done = recorder.steps_in_bag
        if reason.startswith("disk full"):
            raise GraphError(f"{experiment.name}: {reason}; bag closed with {done} steps"
                             + (f"; {close_error}" if close_error else ""))
    if close_error:
        reason = f"{reason}; {close_error}" if reason else close_error
    if reason:
        raise GraphError(f"{experiment.name}: {reason} (bag closed with {done} steps: "
                         f"{bag_dir})")
    return RunResult(bag_dir, done, finished - started, loop_wall_s, log_dir, peak_rss_mb,
                     startup.seconds() if "handshake" in startup.marks else {})


def _bridge(port: int | None, context: rclpy.Context):
    """The live Foxglove bridge, imported only when asked for (the SDK, the player's code)."""
    if port is None:
        return _NoBridge()
    from experiment_runner import foxglove_bridge
    return foxglove_bridge.in_process(port, context)


class _NoBridge:
    def tee(self, tap: StepTap) -> StepTap:
        return tap

    def close(self) -> None:
        pass


def _keep_traceback(path: Path, text: str) -> str:
    """Write a failure's traceback once (a first one is never overwritten); says where it
    is, or in one line why it could not be written (a full disk)."""
    try:
        with open(path, "x", encoding="utf-8") as stream:
            stream.write(text)
    except FileExistsError:
        return f"traceback of an earlier failure kept in {path}"
    except OSError as exc:
        path.unlink(missing_ok=True)  # no empty or half file beside a good bag
        return f"traceback not written: {exc.strerror or exc}"
    return f"traceback in {path}"


def _rejected_commands(plant: PlantNode) -> dict[str, int]:
    """The plant's counts of commands it refused, by reason (answers to the handshake's re-sent
    step 0 are counted apart by the plant, as ``answers_to_resent_states``, not as refusals)."""
    return {reason: n for reason, n in plant.protocol.counts.items()
            if reason in REJECTIONS and n}


def _hosted_plant(context: rclpy.Context, tap: StepTap, parameters_file: Path) -> PlantNode:
    """The plant node in the runner's process, configured from the same file ``ros2 run``
    would get. Its INFO lines would interleave with the runner's progress, so only its
    warnings and errors are printed (an alarm is also the run's reason)."""
    set_logger_level("platform_sim", LoggingSeverity.WARN)
    try:
        return PlantNode(tap=tap, context=context,
                         cli_args=["--ros-args", "--params-file", str(parameters_file)])
    except (ValueError, ParameterException) as exc:
        raise GraphError(f"platform_sim: invalid configuration: {exc}") from exc

