"""The plant node: the emulated platform and drives, stepped in lockstep with a controller.

Publishes /clock and /platform/state once per control period and advances when the command
stamped with that state's time arrives on /servo/command (see platform_sim.lockstep). The drives'
state machine is platform_sim.drive_state's: servo on/off, emergency stop and alarm reset are
services onto it, the watchdogs raise its alarm, and its state, the alarms and the counts of
rejected commands are on /diagnostics. A disabled drive lets the platform coast: time and states
go on. Parameter sets are checked whole and apply from the next step, or are refused with the
parameter's name and why; the read-only parameters (fidelity, period, ...) refuse every set.

A process that hosts the node (the experiment runner does, to record) may pass a ``tap``: it is
handed the exact CDR bytes of every command as it is applied and of every step's /clock and
state just after they are published (so its work overlaps the controller's), and a recorder in
the same process needs no second DDS reader of the per-step topics.
"""
import time
from collections.abc import Callable

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from platform_sim import contract, messages
from platform_sim.config import LOCKSTEP_TICK_S, PlantConfig
from platform_sim.drive_state import FAULT, Drives
from platform_sim.lockstep import LockstepProtocol
from platform_sim.loop_entities import (
    NO_PUBLISHER_EVENTS,
    NO_SUBSCRIPTION_EVENTS,
    PER_STEP_QOS,
    ServedOutsideExecutors,
)
from platform_sim.machine import PlantFault
from platform_sim.node_main import spin_node
from platform_sim.rejections import RejectionWarning
from platform_sim.ros_parameters import ParameterNode, ParameterSet

# Why a command is refused (counted on /diagnostics): decoder, lockstep protocol, model.
REJECTIONS = ("malformed_command", "unaligned_stamp", "duplicate_stamp", "future_stamp",
              "invalid_command")

# (topic, CDR bytes, stamp in ns): called once per step and per-step topic, repeats possible.
StepTap = Callable[[str, bytes, int], None]


def _no_tap(topic: str, cdr: bytes, stamp_ns: int) -> None:
    """The tap of a plant nobody records in-process."""


class PlantNode(ParameterNode):
    def __init__(self, tap: StepTap = _no_tap, **node_options) -> None:
        super().__init__("platform_sim", **node_options)
        self._tap = tap
        self.params = ParameterSet(self, PlantConfig)
        self.config: PlantConfig = self.params.value
        loop = self.config.loop
        self.machine = self.config.build_machine()
        self.measurement = self.machine.reset(self.config.initial_position)
        self.drives = Drives(self.machine, loop.saturation_alarm_s)
        self.protocol = LockstepProtocol(self.machine.period_ns, loop.max_steps)
        self.last_reason = ""
        self.rejections = RejectionWarning("commands")  # the WARN of rejected commands
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since = time.monotonic()
        self._loop_started = self.loop_wall_s = 0.0  # wall time of steps 1..last (the steady loop)
        self._announced_pause = -1  # the step whose pause /diagnostics has reported
        self._observers_matched = False  # loop.observers: the hold of step 0 is over
        self._unanswered_resends = 0  # copies of step 0 re-sent by the handshake
        self._handshake_readers = 0  # readers of the states when step 0 was last sent
        self.first_reader_s = 0.0  # time.monotonic() when a reader of the states first matched

        self.clock_pub = self.create_publisher(ClockMsg, contract.CLOCK_TOPIC, PER_STEP_QOS,
                                               event_callbacks=NO_PUBLISHER_EVENTS)
        self.state_pub = self.create_publisher(JointState, contract.STATE_TOPIC, PER_STEP_QOS,
                                               event_callbacks=NO_PUBLISHER_EVENTS)
        self.diag_pub = self.create_publisher(messages.DiagnosticArray,
                                              contract.DIAGNOSTICS_TOPIC, 10)
        # Lockstep: served by spin_node (or the runner) outside the executor, spin_per_step;
        # free-running, the step timer needs the executor.
        commands = self.create_subscription(
            JointState, contract.COMMAND_TOPIC, self._on_command, PER_STEP_QOS, raw=True,
            event_callbacks=NO_SUBSCRIPTION_EVENTS,
            callback_group=ServedOutsideExecutors() if loop.lockstep else None)
        self.per_step_subscription = commands if loop.lockstep else None
        self.create_service(SetBool, "/platform/servo_on", self._on_servo_on)
        self.create_service(Trigger, "/platform/emergency_stop", self._on_emergency_stop)
        self.create_service(Trigger, "/platform/reset_alarm", self._on_reset_alarm)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if loop.lockstep:
            self.create_timer(LOCKSTEP_TICK_S, self._on_tick, clock=self._wall)
        else:
            self._held_forces, self._held_step = np.zeros(2), None
            self._free_run_timer = self._start_free_run_timer()
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self._state_msgs = self._step0_msgs = self._messages_for(self.measurement)
        if loop.lockstep:
            self._publish_if_allowed()
        self._last_handshake = time.monotonic()
        self.get_logger().info(
            f"{self.config.fidelity} plant, period {loop.period_s * 1e3:g} ms, "
            f"{'lockstep' if loop.lockstep else 'free-running'}")

    # -- parameters ------------------------------------------------------------------------
    def _on_set_parameters(self, params: list) -> SetParametersResult:
        """The whole new set checked (ranges, consistency, the machine's own checks), then
        applied between two steps; a set that does not fit is refused and changes nothing."""
        result, value = self.params.validate_change(params)
        if not result.successful or value is None:
            return result
        old = self.config
        if value.loop.observers > old.loop.observers and self._observers_matched:
            return SetParametersResult(successful=False, reason=(
                "loop.observers: step 0 has gone out already; the hold is for step 0 only"))
        try:
            if (value.platform, value.drive, value.disturbances) != (
                    old.platform, old.drive, old.disturbances):
                self.machine.reconfigure(value.platform, value.drive, value.disturbances)
            self.drives.configure(value.loop.saturation_alarm_s)
        except (ValueError, ArithmeticError) as exc:  # a set never ends the node
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = value
        self.get_logger().info(f"set {', '.join(f'{p.name}={p.value}' for p in params)}")
        if not value.loop.lockstep and value.loop.real_time_factor != old.loop.real_time_factor:
            self.destroy_timer(self._free_run_timer)
            self._free_run_timer = self._start_free_run_timer()
        if value.loop.lockstep:
            self._publish_if_allowed()  # the new pause step may release the held state
        return result

    # -- the loop ------------------------------------------------------------------------
    def _messages_for(self, m: contract.PlatformMeasurement):
        return messages.clock_cdr(m.time_ns), messages.encode_state(m)

    @property
    def paused(self) -> bool:
        """Holding the current step's state back (``loop.pause_at_step``, or step 0 for
        ``loop.observers``)."""
        loop, step = self.config.loop, self.protocol.step
        held = (0 < loop.pause_at_step == step  # (per step: no call unless at step 0)
                or (not step and not self._observers_matched and self._awaiting_observers()))
        return held and loop.lockstep and self.protocol.may_publish()

    def _awaiting_observers(self) -> bool:
        """Whether step 0 is held for ``loop.observers`` readers beyond the controller (it is
        released once they have matched, or the parameter is set to 0, and never held again)."""
        if self._observers_matched or self.protocol.step:
            return False
        wanted = self.config.loop.observers
        readers = self.state_pub.get_subscription_count() if wanted else 0
        if wanted and readers < wanted + 1:
            return True
        self._observers_matched = True
        if wanted:
            self.get_logger().info(f"{readers} readers of {contract.STATE_TOPIC} matched "
                                   f"(loop.observers {wanted} and the controller): step 0 "
                                   "goes out")
        return False

    def _pause_text(self) -> str:
        if self.protocol.step == 0 and not self._observers_matched:
            return (f"holding step 0 for observers: {self.state_pub.get_subscription_count()} "
                    f"of {self.config.loop.observers + 1} readers of {contract.STATE_TOPIC} "
                    "matched (loop.observers and the controller)")
        return f"paused at step {self.protocol.step} (loop.pause_at_step)"

    def _publish_if_allowed(self, tap: bool = True) -> bool:
        """Publish the step's state unless it is held back; whether it was published (and,
        with ``tap``, tapped)."""
        if self.drives.state == FAULT or not self.protocol.may_publish():
            return False
        if self.paused:
            if self._announced_pause != self.protocol.step:
                self._announced_pause = self.protocol.step
                self.get_logger().info(f"{self._pause_text()}: holding its state back")
                self._publish_diagnostics()
            return False
        self._publish_state(tap)
        self.protocol.mark_published()
        self._waiting_since = time.monotonic()  # also the time of the last good step
        if self._announced_pause == self.protocol.step:
            self.get_logger().info(f"released step {self.protocol.step}: the loop goes on")
            self._announced_pause = -1
        return True

    def _publish_state(self, tap: bool = True) -> None:
        clock_msg, state_msg = self._state_msgs
        self.clock_pub.publish(clock_msg)
        self.state_pub.publish(state_msg)
        if tap:
            self._tap_state()

    def _tap_state(self) -> None:
        clock_msg, state_msg = self._state_msgs
        stamp_ns = self.measurement.time_ns
        self._tap(contract.CLOCK_TOPIC, clock_msg, stamp_ns)
        self._tap(contract.STATE_TOPIC, state_msg, stamp_ns)

    def _reject(self, reason: str, detail: str) -> None:
        self.protocol.counts[reason] += 1
        self.last_reason = f"{reason}: {detail}"
        raised = self.rejections.reject(self.last_reason, self.protocol.counts["applied_commands"],
                                        time.monotonic())
        if self.protocol.counts[reason] == 1 or raised:
            self.get_logger().warning(f"rejected a command ({self.last_reason})")
            self._publish_diagnostics()

    def _settle_warnings(self) -> bool:
        """Clear the WARN of rejected commands after a second of good steps; whether it did."""
        if self.rejections.settle(self.protocol.counts["applied_commands"], self._waiting_since):
            self.get_logger().info(self.rejections.cleared)
            return True
        return False

    def _on_command(self, cdr: bytes) -> None:
        try:
            stamp_ns, forces = messages.decode_command(cdr)
        except messages.BadMessage as exc:
            self._reject("malformed_command", str(exc))
            return
        if not self.config.loop.lockstep:
            self._hold_command(cdr, stamp_ns, forces)
            return
        kind = self.protocol.classify_command(stamp_ns)
        if kind == "duplicate_stamp" and stamp_ns == 0 and self._unanswered_resends:
            # The controller answers every copy of step 0 it gets: expected, not a rejection.
            self._unanswered_resends -= 1
            self.protocol.counts["answers_to_resent_states"] += 1
            return
        if kind != "current":
            self._reject(kind, f"stamp {stamp_ns} ns while at step {self.protocol.step}")
            return
        if self.drives.state == FAULT:
            self.protocol.counts["ignored_after_fault"] += 1
            return
        step = self.protocol.step
        more = self._step(forces)
        published = False
        if more:
            self._state_msgs = self._messages_for(self.measurement)
            published = self._publish_if_allowed(tap=False)
        # The tap's work (a recorder's, a bridge's) while the controller computes, off the
        # loop's critical path; in step order, the command first.
        if self.protocol.step > step:  # applied (a rejected one is not in the tap)
            self._tap(contract.COMMAND_TOPIC, cdr, stamp_ns)
        if published:
            self._tap_state()

    def _step(self, forces: np.ndarray) -> bool:
        """Advance one period; False if the step did not happen or the run is over."""
        state = self.drives.state
        try:
            self.measurement = self.drives.advance(forces)
        except ValueError as exc:
            self._reject("invalid_command", str(exc))
            return False
        except PlantFault:
            self._report_drive_state()
            return False
        if self.drives.state != state:  # an alarm raised by the step
            self._report_drive_state()
        self.protocol.advanced()
        self.protocol.counts["applied_commands"] += 1
        if self.protocol.step == 1:
            self._loop_started = time.monotonic()
        if self.protocol.finished:
            self.loop_wall_s = time.monotonic() - self._loop_started
            per_step_us = self.loop_wall_s / max(self.protocol.step - 1, 1) * 1e6
            self.get_logger().info(f"finished {self.protocol.step} steps, "
                                   f"{per_step_us:.0f} us per step")
            self._publish_diagnostics()
            return False
        return True

    # -- free-running (real-time) mode: the plant keeps time, the last command holds -------
    def _start_free_run_timer(self):
        loop = self.config.loop
        return self.create_timer(loop.period_s / loop.real_time_factor, self._on_free_run_tick,
                                 clock=self._wall)

    def _hold_command(self, cdr: bytes, stamp_ns: int, forces: np.ndarray) -> None:
        step, rest = divmod(stamp_ns, self.machine.period_ns)
        if rest or step > self.protocol.step:
            self._reject("future_stamp", f"stamp {stamp_ns} ns while at step {self.protocol.step}")
        elif self._held_step is not None and step <= self._held_step:
            self._reject("duplicate_stamp", f"stamp {stamp_ns} ns after step {self._held_step}")
        else:
            self._held_forces, self._held_step = forces, step
            self._waiting_since = time.monotonic()  # free-running: the last good command
            self._tap(contract.COMMAND_TOPIC, cdr, stamp_ns)

    def _on_free_run_tick(self) -> None:
        if self.drives.state == FAULT or self.protocol.finished:
            return
        late = self.protocol.step - (self._held_step if self._held_step is not None else 0)
        if (self._held_step is not None and late > self.config.loop.missed_commands_limit
                and not self.drives.latched):
            self._alarm(f"watchdog: no fresh command for {late} periods (controller "
                        "stopped, hung or too slow for real time)")
        if self._step(self._held_forces):
            self._state_msgs = self._messages_for(self.measurement)
            self._publish_state()

    def _on_tick(self) -> None:
        now = time.monotonic()
        if self.rejections.active and self._settle_warnings():
            self._publish_diagnostics()
        if self.protocol.in_handshake:
            if self.protocol.may_publish():  # step 0 held for observers: matched yet?
                self._publish_if_allowed()
                return
            # At its interval, and at once when a reader has matched since (the controller:
            # then it need not wait out the interval).
            readers = self.state_pub.get_subscription_count()
            due = (now - self._last_handshake >= self.config.loop.handshake_interval_s
                   or readers > self._handshake_readers)
            if readers and not self.first_reader_s:
                self.first_reader_s = now
            if due and not self.drives.state == FAULT:
                self._last_handshake, self._handshake_readers = now, readers
                clock_msg, state_msg = self._step0_msgs
                self.clock_pub.publish(clock_msg)
                self.state_pub.publish(state_msg)
                self._unanswered_resends += 1
            return
        if (self.protocol.awaiting_command and not self.drives.latched
                and now - self._waiting_since > self.config.loop.command_timeout_s):
            self._alarm(f"watchdog: no command for step {self.protocol.step} within "
                        f"{self.config.loop.command_timeout_s:g} s (controller stopped "
                        "or hung)")

    # -- drive states ----------------------------------------------------------------------
    def _alarm(self, cause: str) -> None:
        self.drives.raise_alarm(cause)
        self._report_drive_state()

    def _report_drive_state(self) -> None:
        if self.drives.latched:
            self.get_logger().error(f"drives disabled: {self.drives.description}")
        self._publish_diagnostics()

    def _on_servo_on(self, request: SetBool.Request, response: SetBool.Response):
        before = self.drives.state
        response.success, response.message = self.drives.servo_on(bool(request.data))
        if self.drives.state != before:
            self.get_logger().info(f"{self.drives.state} (servo_on {bool(request.data)})")
        elif not response.success:
            self.get_logger().warning(f"servo_on {bool(request.data)} {response.message}")
        self._publish_diagnostics()
        return response

    def _on_emergency_stop(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = True, self.drives.emergency_stop()
        self._report_drive_state()
        return response

    def _on_reset_alarm(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.drives.reset()
        if response.message.startswith("cleared"):
            self.get_logger().info(f"drives enabled again, reset_alarm {response.message}")
        elif not response.success:
            self.get_logger().warning(f"reset_alarm {response.message}")
        self._waiting_since = time.monotonic()  # the lockstep watchdog starts again
        self._publish_diagnostics()
        return response

    def _publish_diagnostics(self) -> None:
        if self.rejections.active:
            self._settle_warnings()
        drives = self.drives
        if drives.latched:
            level, text = "ERROR", drives.description
        elif self.protocol.finished:
            level, text = "OK", f"finished {self.protocol.step} steps"
        elif self.paused:
            level, text = "OK", self._pause_text()
        elif self.rejections.active:
            level, text = "WARN", self.rejections.warning
        else:
            level, text = "OK", self.rejections.history(drives.state)
        values = {"step": self.protocol.step, "sim_time_ns": self.protocol.stamp_ns,
                  "drive_state": drives.state, "servo_enabled": drives.enabled,
                  "alarm": drives.cause or "none", "paused": self.paused,
                  "finished": self.protocol.finished, "loop_wall_s": self.loop_wall_s,
                  # DDS readers matched with the states (each costs every step's write)
                  "state_readers": self.state_pub.get_subscription_count(),
                  **dict(self.protocol.counts)}
        status = messages.status("platform_sim: drives", contract.PLANT_HARDWARE_ID, level,
                                 text, values)
        self.diag_pub.publish(messages.diagnostics_message(self.protocol.stamp_ns, [status]))


def main(args: list[str] | None = None) -> int:
    return spin_node(PlantNode, "platform_sim", args)


if __name__ == "__main__":
    raise SystemExit(main())
