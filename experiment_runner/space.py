"""How much disk a run's bag will take, known before the run starts (issue 27, item 1).

A lockstep run writes the same three messages every step (/clock, the state, the command), so
its bag's size is its steps times the bytes a step takes once its chunk is compressed, plus
what is written once (schemas, the latched reference and configuration, the summary) and the
bag's reserve. The bytes per step are measured, not guessed: the run is computed in-process
(the same plant and law, in a fraction of a second for thousands of steps; a long run through
a shortened copy), its steps encoded as the plant publishes them and written through the MCAP
library in chunks of the recorder's size and compression. /diagnostics (a few per second of
wall time) and parameter events add a margin (DIAGNOSTICS_MARGIN).
"""
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from experiment_runner.bag.schemas import message_definition
from experiment_runner.bag.writer import (
    COMPRESSIONS,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_EVERY_MESSAGES,
    RESERVE_BYTES,
    format_bytes,
    free_bytes,
)
from experiment_runner.experiment import Experiment, configuration_json
from platform_sim import contract, messages

SAMPLE_STEPS = 20_000  # steps encoded and compressed to measure a step's bytes
SIMULATED_STEPS = 200_000  # a longer run is measured on a shortened copy
DIAGNOSTICS_MARGIN = 0.05  # /diagnostics and /parameter_events, over the per-step bytes
FIXED_MARGIN = 64 * 1024  # schemas, channels, the summary, metadata.yaml, the logs' first lines


@dataclass(frozen=True)
class BagEstimate:
    steps: int
    bytes_per_step: float  # compressed, as measured
    fixed_bytes: int  # written once: the reference, configuration, schemas, summary, reserve
    compression: str

    @property
    def total_bytes(self) -> int:
        return round(self.steps * self.bytes_per_step * (1 + DIAGNOSTICS_MARGIN)
                     + self.fixed_bytes)

    def describe(self) -> str:
        return (f"about {format_bytes(self.total_bytes)} ({self.steps} steps at "
                f"{self.bytes_per_step:.0f} B a step in {self.compression} chunks)")


def _shortened(experiment: Experiment) -> Experiment:
    """A copy of a long run with about SIMULATED_STEPS steps (its trajectory cut short)."""
    if experiment.steps <= SIMULATED_STEPS:
        return experiment
    data = experiment.to_dict()
    trajectory = data["trajectory"]
    factor = SIMULATED_STEPS / experiment.steps
    if trajectory.get("profile") == "cyclic":
        trajectory["cycles"] = max(1, int(trajectory["cycles"] * factor))
    elif trajectory.get("duration_s"):
        trajectory["duration_s"] = trajectory["duration_s"] * factor
    return Experiment.from_dict(data)


def _sample_steps(experiment: Experiment) -> list[tuple[bytes, bytes, bytes]]:
    """(clock, state, command) CDR of the run's first steps, as the plant's tap gives them.
    An external or remote controller is not computed here: its steps are the reference's, at
    rest, with zero forces (a lower bound of the entropy: compressed a little better)."""
    from experiment_runner.inprocess import run_in_process
    count = min(experiment.steps, SAMPLE_STEPS)
    if experiment.spec is not None:
        record = run_in_process(_shortened(experiment))
        rows = zip(record.state_time_ns[:count], record.position[:count],
                   record.velocity[:count], record.applied_force_n[:count],
                   record.command_force_n[:count], strict=True)
    else:
        period_ns = round(experiment.period_s * 1e9)
        zeros8, zeros2 = [0.0] * len(contract.STATE_JOINTS), [0.0, 0.0]
        rows = ((k * period_ns, zeros8, zeros8, zeros2, zeros2) for k in range(count))
    out = []
    for time_ns, position, velocity, applied, command in rows:
        time_ns = int(time_ns)
        state = messages.encode_state(contract.PlatformMeasurement(
            time_ns, np.asarray(position), np.asarray(velocity), np.asarray(applied)))
        out.append((messages.clock_cdr(time_ns), state,
                    messages.encode_command(time_ns, np.nan_to_num(np.asarray(command)))))
    return out


def estimate_bag(experiment: Experiment, compression: str = "zstd") -> BagEstimate:
    """The bag's size for ``experiment`` recorded with ``compression``."""
    from servo_controller.trajectory_layout import trajectory_cdr
    sample = _sample_steps(experiment)
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=COMPRESSIONS[compression])
    writer.start(profile="ros2", library="estimate")
    channels = []
    for topic, type_name in ((contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock"),
                             (contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
                             (contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState")):
        schema = writer.register_schema(type_name, "ros2msg",
                                        message_definition(type_name).encode())
        channels.append(writer.register_channel(topic, "cdr", schema, {}))
    writer.flush()
    start = stream.tell()
    per_chunk = max(1, DEFAULT_FLUSH_EVERY_MESSAGES // 3)
    for k, step in enumerate(sample):
        for channel, payload in zip(channels, step, strict=True):
            writer.add_message(channel, k, payload, k, k)
        if (k + 1) % per_chunk == 0:
            writer.flush()
    writer.flush()
    per_step = (stream.tell() - start) / max(len(sample), 1)
    latched = io.BytesIO()  # the reference and configuration, compressed like the rest
    once = Writer(latched, compression=COMPRESSIONS[compression])
    once.start(profile="ros2", library="estimate")
    schema = once.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    channel = once.register_channel("/latched", "cdr", schema, {})
    once.add_message(channel, 0, trajectory_cdr(experiment.reference()), 0, 0)
    once.add_message(channel, 0, configuration_json(experiment).encode(), 0, 1)
    once.finish()
    definitions = sum(len(message_definition(t)) for t in (
        "rosgraph_msgs/msg/Clock", "sensor_msgs/msg/JointState",
        "diagnostic_msgs/msg/DiagnosticArray", "rcl_interfaces/msg/ParameterEvent",
        "trajectory_msgs/msg/JointTrajectory", "std_msgs/msg/String"))
    # schemas twice (the file's start and its summary), the configuration in the metadata
    # records (start and close) and metadata.yaml, the chunk indexes, the reserve
    chunks = experiment.steps / per_chunk
    fixed = (latched.tell() + 2 * definitions + 3 * len(configuration_json(experiment))
             + round(chunks * 250) + RESERVE_BYTES + FIXED_MARGIN)
    return BagEstimate(experiment.steps, per_step, fixed, compression)


def nearest_existing(path: Path) -> Path:
    path = Path(path).absolute()
    while not path.exists():
        path = path.parent
    return path


def space_problem(experiment: Experiment, output: Path, compression: str) -> str:
    """Why the run's bag would not fit under ``output`` ("" if it fits)."""
    estimate = estimate_bag(experiment, compression)
    where = nearest_existing(output)
    free = free_bytes(where)
    if free >= estimate.total_bytes:
        return ""
    return (f"{experiment.name}: the bag needs {estimate.describe()}; {where} has "
            f"{format_bytes(free)} free (--no-space-check runs it anyway)")

