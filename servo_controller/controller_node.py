"""What every controller node of the graph does around its control law.

Each command answers one state message and carries its stamp: no ``now()`` and no timer in the
loop, so the loop runs at whatever speed the plant steps it and is deterministic. A repeated
state (the plant re-sends step 0 at start-up) gets the same command again without running the law
twice. A parameter set is a transaction: the whole new set is checked (ranges, consistency, the
law's stability unless allow_unstable_design) and applied from the next period, or refused with
the parameter's name and why; the node never exits over a set. The servo alarms are
servo_controller.laws.alarms's. Malformed states are rejected and counted; a state that stops
coming raises an ERROR diagnostic that names what the plant's own /diagnostics say (an
e-stop, an alarm, a pause); the node never publishes a non-finite force.
"""
import time
from collections import Counter

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from platform_sim import contract, messages
from platform_sim.loop_entities import (
    NO_PUBLISHER_EVENTS,
    NO_SUBSCRIPTION_EVENTS,
    PER_STEP_QOS,
    ServedOutsideExecutors,
)
from platform_sim.rejections import RejectionWarning
from platform_sim.ros_parameters import ParameterNode, ParameterSet, named
from servo_controller.laws.alarms import ServoAlarms
from servo_controller.messages import trajectory_from_cdr
from servo_controller.registry import CONTROLLERS, NODE_PARAMETERS, ControllerSpec


class ControllerNode(ParameterNode):
    """A built-in control law (servo_controller.registry) behind the graph's topic contract.

    The law has ``compute(measurement, reference) -> forces``, ``set_parameters(params)`` and
    optionally ``alarms`` (active alarm names) and ``warnings`` (design warnings).
    """

    def __init__(self, spec: ControllerSpec) -> None:
        super().__init__(spec.node_name,
                         parameter_overrides=[Parameter("use_sim_time", value=True)])
        self.declare_parameter("period_s", 1e-3, ParameterDescriptor(
            description="control period, the plant's [s]", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=1e-5, to_value=0.1)]))
        self.declare_parameter("stale_state_timeout_s", NODE_PARAMETERS["stale_state_timeout_s"],
                               ParameterDescriptor(
            description="wall-clock time without a state before the state is reported stale "
                        "[s]", floating_point_range=[FloatingPointRange(from_value=0.01,
                                                                        to_value=3600.0)]))
        self.declare_parameter("following_error_limit_m",
                               NODE_PARAMETERS["following_error_limit_m"], ParameterDescriptor(
            description="servo alarm (FANUC excess error): travel error beyond this stops the "
                        "motion (zero force) until ~/reset_alarm; 0 = off [m]",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0)]))
        self._stale_state_timeout_s = self.get_parameter("stale_state_timeout_s").value
        self.servo_alarms = ServoAlarms(self.get_parameter("following_error_limit_m").value)
        self.params = ParameterSet(self, spec.params_cls)
        period_s = self.get_parameter("period_s").value
        try:
            self.law = spec.build(self.params.value, period_s)
        except (ValueError, ArithmeticError) as exc:  # named as a refused live set names it
            raise ValueError(named(str(exc), self.params.changed()
                                   + (["period_s"] if period_s != 1e-3 else []))) from None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.trajectory = None
        self.counts: Counter = Counter()
        self.last_reason = ""
        self.rejections = RejectionWarning("inputs")  # the WARN of rejected input
        self.plant_drives = ""  # the plant's drive state, from its /diagnostics
        self._last_stamp_ns = -1
        self._last_command: bytes | None = None
        self._last_state_wall = None
        self._state_before_trajectory: bytes | None = None  # answered when the reference comes
        self._stale = False
        self._last_stale_check = time.monotonic()

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.command_pub = self.create_publisher(JointState, contract.COMMAND_TOPIC,
                                                 PER_STEP_QOS, event_callbacks=NO_PUBLISHER_EVENTS)
        self.diag_pub = self.create_publisher(messages.DiagnosticArray,
                                              contract.DIAGNOSTICS_TOPIC, 10)
        # Served by spin_node outside the executor (spin_per_step): the loop's one wake-up a step.
        self.per_step_subscription = self.create_subscription(
            JointState, contract.STATE_TOPIC, self._on_state, PER_STEP_QOS, raw=True,
            event_callbacks=NO_SUBSCRIPTION_EVENTS, callback_group=ServedOutsideExecutors())
        self.create_subscription(JointTrajectory, contract.TRAJECTORY_TOPIC,
                                 self._on_trajectory, latched, raw=True)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS_TOPIC,
                                 self._on_diagnostics, 10)
        self.create_service(Trigger, "~/reset_alarm", self._on_reset_alarm)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._check_stale, clock=wall)
        self.create_timer(1.0, self._publish_diagnostics, clock=wall)
        for warning in getattr(self.law, "warnings", ()):
            self.get_logger().warning(warning)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Check the whole set; apply it between two periods, or refuse it changing nothing."""
        result, value = self.params.validate_change(params)
        if not result.successful:
            return result
        node = {p.name: p.value for p in params}
        if value is not None:  # rclpy has checked types, ranges and read-only already
            warnings = len(getattr(self.law, "warnings", ()))
            try:
                self.law.set_parameters(value)  # ValueError, old parameters kept, if unfit
            except (ValueError, ArithmeticError) as exc:  # name the parameters, if it does not
                return SetParametersResult(successful=False, reason=named(str(exc), list(node)))
            for warning in getattr(self.law, "warnings", ())[warnings:]:
                self.get_logger().warning(warning)
        if "following_error_limit_m" in node:
            self.servo_alarms.configure(node["following_error_limit_m"])
        if "stale_state_timeout_s" in node:
            self._stale_state_timeout_s = node["stale_state_timeout_s"]
        self.get_logger().info(f"set {', '.join(f'{k}={v}' for k, v in node.items())}")
        return result

    def _on_trajectory(self, cdr: bytes) -> None:
        try:
            self.trajectory = trajectory_from_cdr(cdr)
        except messages.BadMessage as exc:
            self._reject("bad_trajectory", str(exc))
            return
        self.get_logger().info(
            f"reference: {len(self.trajectory.time_ns)} points, "
            f"{self.trajectory.duration_ns / 1e9:g} s")
        if self._state_before_trajectory is not None:  # answered now, not at its next re-send
            cdr, self._state_before_trajectory = self._state_before_trajectory, None
            self._on_state(cdr)

    def _reject(self, reason: str, detail: str) -> None:
        self.counts[reason] += 1
        self.last_reason = f"{reason}: {detail}"
        raised = self.rejections.reject(self.last_reason, self.counts["commands"],
                                        time.monotonic())
        if self.counts[reason] == 1 or raised:
            self.get_logger().warning(f"rejected ({self.last_reason})")
            self._publish_diagnostics()

    def _on_state(self, cdr: bytes) -> None:
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info("states again: the stale state is cleared")
            self._publish_diagnostics()
        try:
            measurement = messages.decode_state(cdr)
        except messages.BadMessage as exc:
            self._reject("malformed_state", str(exc))
            return
        stamp_ns = measurement.time_ns
        if stamp_ns == self._last_stamp_ns and self._last_command is not None:
            self.command_pub.publish(self._last_command)  # a repeat: the same answer again
            self.counts["repeated_states"] += 1
            return
        if stamp_ns < self._last_stamp_ns:
            self._reject("out_of_order_state", f"stamp {stamp_ns} after {self._last_stamp_ns}")
            return
        if self.trajectory is None:
            self.counts["states_before_trajectory"] += 1
            self._state_before_trajectory = cdr
            return
        reference = self.trajectory.sample(stamp_ns)
        latched = self.servo_alarms.alarm
        try:
            forces = self.servo_alarms.command(self.law, measurement, reference)
            command = messages.encode_command(stamp_ns, forces)
        except ValueError as exc:
            self._reject("non_finite_output", str(exc))
            return
        if self.servo_alarms.alarm and not latched:
            self.get_logger().error(f"servo alarm, motion stopped: {self.servo_alarms.alarm}")
            self._publish_diagnostics()
        self.command_pub.publish(command)
        self._last_stamp_ns, self._last_command = stamp_ns, command
        self.counts["commands"] += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == contract.PLANT_HARDWARE_ID:
                values = {kv.key: kv.value for kv in status.values}
                on = values.get("drive_state") == "servo on" and values.get("paused") != "True"
                drives = "" if on else status.message
                if drives != self.plant_drives:
                    self.get_logger().info(f"the plant reports: {drives}" if drives else
                                           "the plant's drives are on again")
                self.plant_drives = drives

    def _on_reset_alarm(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = True, self.servo_alarms.reset()
        if response.message.startswith("cleared"):
            self.get_logger().info(f"servo alarm {response.message} (reset_alarm)")
        self._publish_diagnostics()
        return response

    def _check_stale(self) -> None:
        now = time.monotonic()
        blocked = now - self._last_stale_check > 0.5  # this node was busy: states may be queued
        if (self.rejections.active and self._last_state_wall is not None
                and self.rejections.settle(self.counts["commands"], self._last_state_wall)):
            self.get_logger().info(self.rejections.cleared)
            self._publish_diagnostics()
        self._last_stale_check = now
        timeout = self._stale_state_timeout_s
        # Armed once this node has answered a state: before, the loop is still starting (the
        # reference, or a DDS repair after a start-up burst, may hold the states up for
        # seconds), and the runner's start-up timeout is the judge of a plant that never comes.
        if blocked or self._last_command is None:
            return
        if not self._stale and now - self._last_state_wall > timeout:
            self._stale = True
            self.get_logger().error(f"stale state: none for {timeout:g} s ({self._plant_said()})"
                                    "; publishing nothing")
            self._publish_diagnostics()

    def _plant_said(self) -> str:
        return (f"the plant reports: {self.plant_drives}" if self.plant_drives
                else "the plant stopped publishing")

    def _publish_diagnostics(self) -> None:
        if self._stale:
            level, text = "ERROR", f"stale state: {self._plant_said()}"
        elif self.servo_alarms.alarm:
            level, text = "ERROR", f"servo alarm: {self.servo_alarms.alarm}"
        elif self.trajectory is None:
            level, text = "WARN", "waiting for the reference trajectory"
        elif self.plant_drives:
            level, text = "WARN", f"drives not on: the plant reports {self.plant_drives}"
        elif self.rejections.active:
            level, text = "WARN", self.rejections.warning
        else:
            level, text = "OK", self.rejections.history("running")
        values = {"last_stamp_ns": self._last_stamp_ns, **dict(self.counts)}
        status = messages.status(f"{self.get_name()}: controller", self.get_name(), level,
                                 text, values)
        stamp = max(self._last_stamp_ns, 0)
        self.diag_pub.publish(messages.diagnostics_message(stamp, [status]))


def make_controller_node(name: str):
    """A factory for ``spin_node``: the node of the built-in controller ``name``."""
    return lambda: ControllerNode(CONTROLLERS[name])
