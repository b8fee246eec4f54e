"""The plant node: the emulated platform and drives, stepped in lockstep with a controller.

Publishes /clock and /platform/state once per control period and advances when the command
stamped with that state's time arrives on /servo/command (see platform_sim.lockstep). Drive
states (servo on/off, emergency stop, alarm reset) are services; the drive state, alarms and the
counts of rejected commands are on /diagnostics.

A process that hosts the node (the experiment runner does, to record) may pass a ``tap``: it is
handed the exact CDR bytes of every step's /clock and state as they are published and of every
command as it is applied, so a recorder in the same process needs no second DDS reader of the
per-step topics.
"""
import time
from collections.abc import Callable

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from platform_sim import contract, messages
from platform_sim.config import PlantConfig
from platform_sim.lockstep import LockstepProtocol
from platform_sim.loop_entities import NO_PUBLISHER_EVENTS, NO_SUBSCRIPTION_EVENTS, PER_STEP_QOS
from platform_sim.machine import PlantFault
from platform_sim.node_main import spin_node
from platform_sim.ros_parameters import ParameterSet

HARDWARE_ID = "emulated_platform"

# Why a command is refused (counted on /diagnostics): decoder, lockstep protocol, model.
REJECTIONS = ("malformed_command", "unaligned_stamp", "duplicate_stamp", "future_stamp",
              "invalid_command")

# (topic, CDR bytes, stamp in ns): called once per step and per-step topic, repeats possible.
StepTap = Callable[[str, bytes, int], None]


def _no_tap(topic: str, cdr: bytes, stamp_ns: int) -> None:
    """The tap of a plant nobody records in-process."""


class PlantNode(Node):
    def __init__(self, tap: StepTap = _no_tap, **node_options) -> None:
        super().__init__("platform_sim", **node_options)
        self._tap = tap
        self.params = ParameterSet(self, PlantConfig)
        self.config: PlantConfig = self.params.value
        loop = self.config.loop
        self.machine = self.config.build_machine()
        self.measurement = self.machine.reset(self.config.initial_position)
        self.protocol = LockstepProtocol(self.machine.period_ns, loop.max_steps)
        self.servo_enabled = True
        self.alarm = ""  # non-empty: the drives are disabled until reset
        self.last_reason = ""
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since = time.monotonic()
        self._loop_started = self.loop_wall_s = 0.0  # wall time of steps 1..last (the steady loop)
        self._saturated_steps = [0, 0]  # per motor: consecutive periods at the force limit

        self.clock_pub = self.create_publisher(ClockMsg, contract.CLOCK_TOPIC, PER_STEP_QOS,
                                               event_callbacks=NO_PUBLISHER_EVENTS)
        self.state_pub = self.create_publisher(JointState, contract.STATE_TOPIC, PER_STEP_QOS,
                                               event_callbacks=NO_PUBLISHER_EVENTS)
        self.diag_pub = self.create_publisher(messages.DiagnosticArray,
                                              contract.DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(JointState, contract.COMMAND_TOPIC, self._on_command,
                                 PER_STEP_QOS, raw=True, event_callbacks=NO_SUBSCRIPTION_EVENTS)
        self.create_service(SetBool, "/platform/servo_on", self._on_servo_on)
        self.create_service(Trigger, "/platform/emergency_stop", self._on_emergency_stop)
        self.create_service(Trigger, "/platform/reset_alarm", self._on_reset_alarm)
        if loop.lockstep:
            self.create_timer(0.02, self._on_tick, clock=self._wall)
        else:
            self._held_forces, self._held_step = np.zeros(2), None
            self.create_timer(loop.period_s / loop.real_time_factor, self._on_free_run_tick,
                              clock=self._wall)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self._state_msgs = self._step0_msgs = self._messages_for(self.measurement)
        if loop.lockstep:
            self._publish_if_allowed()
        self._last_handshake = time.monotonic()
        self.get_logger().info(
            f"{self.config.fidelity} plant, period {loop.period_s * 1e3:g} ms, "
            f"{'lockstep' if loop.lockstep else 'free-running'}")

    # -- the loop ------------------------------------------------------------------------
    def _messages_for(self, m: contract.PlatformMeasurement):
        return messages.clock_cdr(m.time_ns), messages.encode_state(m)

    def _publish_if_allowed(self) -> None:
        if self.alarm or not self.protocol.may_publish():
            return
        self._publish_state()
        self.protocol.mark_published()
        self._waiting_since = time.monotonic()

    def _publish_state(self) -> None:
        clock_msg, state_msg = self._state_msgs
        stamp_ns = self.measurement.time_ns
        self.clock_pub.publish(clock_msg)
        self._tap(contract.CLOCK_TOPIC, clock_msg, stamp_ns)
        self.state_pub.publish(state_msg)
        self._tap(contract.STATE_TOPIC, state_msg, stamp_ns)

    def _reject(self, reason: str, detail: str) -> None:
        self.protocol.counts[reason] += 1
        self.last_reason = f"{reason}: {detail}"
        if self.protocol.counts[reason] == 1:
            self.get_logger().warning(f"rejected a command ({self.last_reason})")
            self._publish_diagnostics()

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
        if kind != "current":
            self._reject(kind, f"stamp {stamp_ns} ns while at step {self.protocol.step}")
            return
        if self.alarm:
            self.protocol.counts["ignored_in_alarm"] += 1
            return
        step = self.protocol.step
        more = self._step(forces)
        if self.protocol.step > step:  # applied (a rejected one is not in the tap)
            self._tap(contract.COMMAND_TOPIC, cdr, stamp_ns)
        if more:
            self._state_msgs = self._messages_for(self.measurement)
            self._publish_if_allowed()

    def _step(self, forces: np.ndarray) -> bool:
        """Advance one period; False if the step did not happen or the run is over."""
        if not self.servo_enabled:
            forces = np.zeros(2)
        try:
            self.measurement = self.machine.advance(forces)
        except ValueError as exc:
            self._reject("invalid_command", str(exc))
            return False
        except PlantFault as exc:
            self._raise_alarm(f"plant fault at step {self.protocol.step}: {exc}")
            return False
        self._watch_saturation()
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
    def _hold_command(self, cdr: bytes, stamp_ns: int, forces: np.ndarray) -> None:
        step, rest = divmod(stamp_ns, self.machine.period_ns)
        if rest or step > self.protocol.step:
            self._reject("future_stamp", f"stamp {stamp_ns} ns while at step {self.protocol.step}")
        elif self._held_step is not None and step <= self._held_step:
            self._reject("duplicate_stamp", f"stamp {stamp_ns} ns after step {self._held_step}")
        else:
            self._held_forces, self._held_step = forces, step
            self._tap(contract.COMMAND_TOPIC, cdr, stamp_ns)

    def _on_free_run_tick(self) -> None:
        if self.alarm or self.protocol.finished:
            return
        late = self.protocol.step - (self._held_step if self._held_step is not None else 0)
        if self._held_step is not None and late > self.config.loop.missed_commands_limit:
            self._raise_alarm(f"watchdog: no fresh command for {late} periods (controller "
                              "stopped, hung or too slow for real time)")
            return
        if self._step(self._held_forces):
            self._state_msgs = self._messages_for(self.measurement)
            self._publish_state()

    def _watch_saturation(self) -> None:
        """The drives' overload alarm: a motor at its limit for saturation_alarm_s."""
        limit_s = self.config.loop.saturation_alarm_s
        if not limit_s:
            return
        at_limit_n = 0.999 * self.config.drive.force_limit_n
        self._saturated_steps = [n + 1 if abs(f) >= at_limit_n else 0 for n, f in
                                 zip(self._saturated_steps, self.measurement.applied_force_n,
                                     strict=True)]
        held = max(self._saturated_steps)
        if held * self.config.loop.period_s >= limit_s:
            motor = self._saturated_steps.index(held) + 1
            self._raise_alarm(f"force saturation: motor {motor} at its "
                              f"{self.config.drive.force_limit_n:g} N limit for "
                              f"{held * self.config.loop.period_s:g} s")

    def _on_tick(self) -> None:
        now = time.monotonic()
        if self.protocol.in_handshake:
            due = now - self._last_handshake >= self.config.loop.handshake_interval_s
            if due and not self.alarm:
                self._last_handshake = now
                clock_msg, state_msg = self._step0_msgs
                self.clock_pub.publish(clock_msg)
                self.state_pub.publish(state_msg)
            return
        if (self.protocol.awaiting_command and not self.alarm
                and now - self._waiting_since > self.config.loop.command_timeout_s):
            self._raise_alarm(f"watchdog: no command for step {self.protocol.step} within "
                              f"{self.config.loop.command_timeout_s:g} s (controller stopped "
                              "or hung)")

    # -- drive states ----------------------------------------------------------------------
    def _raise_alarm(self, cause: str) -> None:
        self.alarm = cause
        self.get_logger().error(f"drives disabled: {cause}")
        self._publish_diagnostics()

    def _on_servo_on(self, request: SetBool.Request, response: SetBool.Response):
        self.servo_enabled = bool(request.data)
        response.success, response.message = True, f"servo {'on' if request.data else 'off'}"
        self._publish_diagnostics()
        return response

    def _on_emergency_stop(self, request: Trigger.Request, response: Trigger.Response):
        self.servo_enabled = False
        self._raise_alarm("emergency stop")
        response.success, response.message = True, "emergency stop: drives disabled"
        return response

    def _on_reset_alarm(self, request: Trigger.Request, response: Trigger.Response):
        cleared, self.alarm = self.alarm, ""
        self.servo_enabled = True
        self._saturated_steps = [0, 0]
        self._waiting_since = time.monotonic()
        response.success = True
        response.message = f"cleared: {cleared}" if cleared else "no alarm"
        self.protocol.resend_current()  # its command may have come during the alarm
        self._publish_if_allowed()
        self._publish_diagnostics()
        return response

    def _publish_diagnostics(self) -> None:
        if self.alarm:
            level, text = "ERROR", self.alarm
        elif self.protocol.finished:
            level, text = "OK", f"finished {self.protocol.step} steps"
        elif self.last_reason:
            level, text = "WARN", f"rejected commands; last: {self.last_reason}"
        else:
            level, text = "OK", "servo on" if self.servo_enabled else "servo off"
        values = {"step": self.protocol.step, "sim_time_ns": self.protocol.stamp_ns,
                  "servo_enabled": self.servo_enabled, "alarm": self.alarm or "none",
                  "finished": self.protocol.finished, "loop_wall_s": self.loop_wall_s,
                  **dict(self.protocol.counts)}
        status = messages.status("platform_sim: drives", HARDWARE_ID, level, text, values)
        self.diag_pub.publish(messages.diagnostics_message(self.protocol.stamp_ns, [status]))


def main(args: list[str] | None = None) -> int:
    return spin_node(PlantNode, "platform_sim", args)


if __name__ == "__main__":
    raise SystemExit(main())
