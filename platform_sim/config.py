"""The plant node's complete configuration, as one frozen dataclass (no rclpy).

The node declares one ROS parameter per leaf field (``platform.mass_kg``, ``drive.force_limit_n``,
...); the in-process runner builds the same machine from the same object, so a graph run and an
in-process run of one configuration are the same computation.
"""
from dataclasses import dataclass, field

from platform_sim.machine import EmulatedMachine
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from platform_sim.parameter_spec import spec, validate_fields

LOCKSTEP_TICK_S = 0.02
"""The lockstep plant's wall-clock tick: the handshake's re-sends and the watchdog are checked
this often."""


@dataclass(frozen=True)
class LoopConfig:
    """How the plant node steps: lockstep (default, deterministic) or free-running real time."""

    period_s: float = field(default=1e-3, metadata=spec(
        "control period: the plant advances this much simulated time per command", "s",
        1e-5, 0.1, read_only=True))
    lockstep: bool = field(default=True, metadata=spec(
        "advance only when the command for the current step has arrived (deterministic); "
        "false: free-running at real_time_factor, holding the last command", read_only=True))
    real_time_factor: float = field(default=1.0, metadata=spec(
        "free-running mode only: simulated seconds per wall-clock second", "", 0.01, 100.0))
    command_timeout_s: float = field(default=3.0, metadata=spec(
        "lockstep watchdog: wall-clock time without the awaited command before the drives "
        "are disabled with an alarm", "s", 0.05, 3600.0))
    missed_commands_limit: int = field(default=5, metadata=spec(
        "free-running watchdog: periods without a fresh command before the drives are "
        "disabled with an alarm", "",
        1, 1000))
    handshake_interval_s: float = field(default=0.1, metadata=spec(
        "start-up: the first state is re-sent at this wall-clock interval until the "
        "controller has answered it (at least the plant's tick, LOCKSTEP_TICK_S)", "s",
        LOCKSTEP_TICK_S, 10.0))
    saturation_alarm_s: float = field(default=2.0, metadata=spec(
        "servo alarm: a motor held at its force limit this long (simulated time) disables the "
        "drives; 0 = off. A limit cycle that only touches the limit is a result, not an alarm",
        "s", 0.0, 3600.0))
    pause_at_step: int = field(default=0, metadata=spec(
        "lockstep only: hold the state of this step back until the parameter changes (a "
        "breakpoint: services called meanwhile act from this step's command on); 0 = none",
        "", 0, 2**40))
    observers: int = field(default=0, metadata=spec(
        "lockstep only: hold step 0 back until this many readers of /platform/state beyond "
        "the controller have matched (a test's probe, a recorder, a Foxglove bridge: each "
        "then sees the run from step 0); a set to 0 releases the hold; 0 = none", "", 0, 1000))
    max_steps: int = field(default=0, metadata=spec(
        "steps to run, then stop stepping and report 'finished'; 0 = unbounded", "", 0,
        2**40, read_only=True))

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.observers and not self.lockstep:
            raise ValueError("observers: lockstep only (a free-running plant does not wait)")


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant node needs; each leaf field is one ROS parameter."""

    fidelity: str = field(default="high_fidelity", metadata=spec(
        "plant model: the paper's analytical 4-state model or the 6-DOF 'solid model'",
        choices=("analytical", "high_fidelity"), read_only=True))
    substeps: int = field(default=0, metadata=spec(
        "integration substeps per control period; 0 = the model's default", "", 0, 10000,
        read_only=True))
    initial_platform_y_m: float = field(default=0.0, metadata=spec(
        "initial travel of the centroid", "m", -1.0, 1.0, read_only=True))
    initial_platform_yaw_rad: float = field(default=0.0, metadata=spec(
        "initial yaw of the platform", "rad", -0.1, 0.1, read_only=True))
    loop: LoopConfig = field(default_factory=LoopConfig)
    platform: PlatformParameters = field(default_factory=PlatformParameters)
    drive: DriveParameters = field(default_factory=DriveParameters)
    disturbances: Disturbances = field(default_factory=Disturbances)

    def __post_init__(self) -> None:
        validate_fields(self)

    def build_machine(self) -> EmulatedMachine:
        return EmulatedMachine(self.fidelity, self.platform, self.drive, self.loop.period_s,
                               substeps=self.substeps or None, disturbances=self.disturbances)

    @property
    def initial_position(self) -> dict[str, float]:
        return {"platform_y": self.initial_platform_y_m,
                "platform_yaw": self.initial_platform_yaw_rad}
