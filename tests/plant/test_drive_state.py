"""The drives' state machine and the controller's servo alarms, without ROS: what a drive does
with its commands in each state, and that a live parameter change continues the same motion."""
import dataclasses

import numpy as np
import pytest
from drive_lag import lagged_forces

from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import DRIVE_EVENTS, run_in_process
from platform_sim.config import PlantConfig
from platform_sim.contract import Y
from platform_sim.drive_state import ALARM, EMERGENCY_STOP, FAULT, SERVO_OFF, SERVO_ON, Drives
from platform_sim.machine import PlantFault
from platform_sim.parameter_spec import build_dataclass
from servo_controller.laws.alarms import ServoAlarms
from servo_controller.reference import ReferenceSample


def drives(saturation_alarm_s: float = 0.0, **plant) -> Drives:
    config = build_dataclass(PlantConfig, {"fidelity": "analytical", **plant})
    machine = config.build_machine()
    machine.reset()
    return Drives(machine, saturation_alarm_s)


def test_emergency_stop_disables_the_drives_and_the_platform_coasts_to_rest():
    d = drives()
    for _ in range(50):  # 2 N per motor for 50 ms
        m = d.advance([2.0, 2.0])
    v0, y0 = m.velocity[Y], m.position[Y]
    assert v0 > 0.02
    assert d.emergency_stop() == "emergency stop: drives disabled"
    assert d.state == EMERGENCY_STOP and not d.enabled
    times, ys, vs = [], [], []
    for _ in range(2000):  # time goes on, the commands no longer reach the motors
        m = d.advance([2.0, 2.0])
        times.append(m.time_ns)
        ys.append(m.position[Y])
        vs.append(m.velocity[Y])
    assert np.all(np.diff(times) == 1_000_000)
    assert abs(m.applied_force_n).max() < 1e-12  # the current loop has let go
    assert vs[-1] == 0.0 and vs[-500:] == [0.0] * 500  # stopped, and held by static friction
    assert np.all(np.diff(ys) >= 0.0)  # coasting forward, never back
    platform = d.machine.platform
    friction_n = platform.mu_s * platform.weight_n
    # Friction alone would stop it after m v0^2 / (2 F); the damping only shortens that.
    assert 0.0 < ys[-1] - y0 < platform.mass_kg * v0 ** 2 / (2 * friction_n)


def test_servo_on_is_refused_while_the_stop_is_latched_and_reset_clears_it():
    d = drives()
    d.emergency_stop()
    ok, why = d.servo_on(True)
    assert not ok and "emergency stop" in why and "reset" in why
    assert d.state == EMERGENCY_STOP
    assert d.reset() == (True, "cleared: emergency stop")
    assert d.state == SERVO_ON and d.reset() == (True, "no alarm")
    assert d.servo_on(False) == (True, SERVO_OFF)
    m = d.advance([50.0, 50.0])
    assert np.all(m.applied_force_n == 0.0)
    assert d.servo_on(True) == (True, SERVO_ON)
    assert np.all(d.advance([50.0, 50.0]).applied_force_n > 0.0)


@pytest.mark.parametrize("delay_periods", [0.3, 1.0, 1.5, 2.0])
@pytest.mark.parametrize("stop, restart", [("emergency_stop", "reset_alarm"),
                                           ("servo_off", "servo_on")])
def test_a_disabled_drive_cancels_the_commands_that_had_not_started(delay_periods, stop,
                                                                    restart):
    """Disabled from step 6 to step 7 (one period): the command acting at t_6 runs on until
    the next one would have started; no command sent before t_7 starts later, so none acts
    after the stop or once the drives are back (as a delay within one period always had it)."""
    period = 1e-3
    d = drives(drive={"computation_delay_s": delay_periods * period})
    commands = 40.0 + 10.0 * np.arange(14)[:, None] * [1.0, -0.5]
    measured = []
    for k, command in enumerate(commands):
        if k == 6:
            DRIVE_EVENTS[stop](d, None)
        if k == 7:
            assert DRIVE_EVENTS[restart](d, None)[0]
        measured.append(d.advance(command).applied_force_n)
    reaching = commands.copy()
    not_started = [j for j in range(6) if j + delay_periods > 6]
    reaching[not_started + [6]] = 0.0  # and the one sent while disabled
    expected = lagged_forces(reaching, [delay_periods] * len(commands),
                             d.machine.drive.current_loop_time_constant_s / period)
    np.testing.assert_allclose(measured, expected, rtol=1e-9, atol=1e-9)


def test_saturation_alarm_fires_once_the_limit_is_held_for_its_time():
    d = drives(saturation_alarm_s=0.01, drive={"force_limit_n": 20.0})
    steps = 0
    while d.state == SERVO_ON:
        d.advance([100.0, 100.0])
        steps += 1
        assert steps < 100
    # The lag reaches 0.999 of the limit after ln(1000) tau = 1.1 ms: two periods, then 10.
    assert d.state == ALARM and "force saturation: motor 1 at its 20 N limit" in d.cause
    assert steps == 11
    assert not d.servo_on(True)[0]
    d.advance([100.0, 100.0])
    assert d.reset()[0] and d.state == SERVO_ON


def test_travel_limit_is_a_fault_that_reset_cannot_clear():
    d = drives(platform={"travel_limit_m": 0.001})
    with pytest.raises(PlantFault, match="travel"):
        for _ in range(1000):
            d.advance([20.0, 20.0])
    assert d.state == FAULT and d.latched
    assert not d.reset()[0] and "restart" in d.reset()[1]
    assert not d.servo_on(True)[0]
    d.emergency_stop()
    assert d.state == FAULT


def test_a_live_change_of_the_same_parameters_continues_bit_identically():
    commands = np.sin(np.arange(400) / 20.0)[:, None] * [3.0, 2.5]
    plain, changed = drives(), drives()
    config = PlantConfig(fidelity="analytical")
    for k, command in enumerate(commands):
        if k == 200:  # a full rebuild with equal parameters: the friction contacts carry over
            changed.machine.reconfigure(config.platform, config.drive, config.disturbances)
        a, b = plain.advance(command), changed.advance(command)
        assert np.array_equal(a.position, b.position) and np.array_equal(a.velocity, b.velocity)


def test_a_live_force_limit_clamps_from_the_next_period_and_a_bad_one_changes_nothing():
    d = drives()
    config = PlantConfig(fidelity="analytical")
    for _ in range(20):
        d.advance([50.0, 50.0])
    d.machine.reconfigure(config.platform, dataclasses.replace(config.drive, force_limit_n=10.0))
    for _ in range(20):
        m = d.advance([50.0, 50.0])
    assert m.applied_force_n == pytest.approx([10.0, 10.0], rel=1e-6)
    before = d.machine.integrator.state.copy()
    with pytest.raises(ValueError, match="computation_delay_s"):
        d.machine.reconfigure(config.platform,
                              dataclasses.replace(config.drive, computation_delay_s=0.01))
    assert np.array_equal(d.machine.integrator.state, before)
    assert d.machine.drive.force_limit_n == 10.0


def test_a_live_delay_beyond_two_periods_is_refused_and_changes_nothing():
    commands = np.sin(np.arange(60) / 5.0)[:, None] * [30.0, 20.0]
    plain, asked = (drives(drive={"computation_delay_s": 1.5e-3}) for _ in range(2))
    platform, drive = asked.machine.platform, asked.machine.drive
    for k, command in enumerate(commands):
        if k == 20:
            with pytest.raises(ValueError, match=r"^computation_delay_s: 0\.0025 s is longer"
                                                 r" than 2 control periods"):
                asked.machine.reconfigure(platform, dataclasses.replace(
                    drive, computation_delay_s=2.5e-3))
        a, b = plain.advance(command), asked.advance(command)
        assert np.array_equal(a.position, b.position), k
        assert np.array_equal(a.applied_force_n, b.applied_force_n), k


class _LawWithAlarm:
    alarms: set = set()

    def compute(self, measurement, reference):
        return np.array([7.0, 7.0])


def test_servo_alarms_latch_zero_force_until_reset():
    law, alarms = _LawWithAlarm(), ServoAlarms(following_error_limit_m=0.001)
    m = drives().machine.measurement
    near = ReferenceSample(np.array([0.0005, 0.0]), np.zeros(2), np.zeros(2))
    far = ReferenceSample(np.array([0.002, 0.0]), np.zeros(2), np.zeros(2))
    assert list(alarms.command(law, m, near)) == [7.0, 7.0]
    assert list(alarms.command(law, m, far)) == [0.0, 0.0]
    assert "excess following error: 2.000 mm beyond 1 mm" in alarms.alarm
    assert list(alarms.command(law, m, near)) == [0.0, 0.0]  # latched
    assert alarms.reset().startswith("cleared: excess following error")
    assert list(alarms.command(law, m, near)) == [7.0, 7.0]
    law.alarms = {"sync_error"}
    assert list(alarms.command(law, m, near)) == [0.0, 0.0]
    assert alarms.alarm.startswith("sync_error at t = 0.000 s")


def short_step(**controller) -> Experiment:
    return Experiment.from_dict({
        "name": "drive_events", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "controller_parameters": controller,
        "trajectory": {"profile": "step", "amplitude_m": 0.002, "settle_s": 0.8}})


def test_in_process_drive_events_act_from_their_step():
    experiment = short_step()
    free = run_in_process(experiment)
    run = run_in_process(experiment, drive_events={60: ["emergency_stop"],
                                                   200: ["reset_alarm"]})
    assert np.array_equal(run.applied_force_n[:61], free.applied_force_n[:61])
    assert np.abs(run.applied_force_n[70:200]).max() < 1e-9
    assert run.command_force_n[60].tolist() == free.command_force_n[60].tolist()
    assert [d.message for d in run.diagnostics] == ["emergency stop", "servo on"]
    assert run.diagnostics[0].level == 2
    assert abs(run.position[-1, Y] - 0.002) < 1e-4  # after the reset it goes on and settles
    with pytest.raises(ValueError, match="unknown event 'stop'"):
        run_in_process(experiment, drive_events={1: ["stop"]})


def test_in_process_following_error_alarm_stops_the_motion():
    run = run_in_process(short_step(following_error_limit_m=0.0005))
    stopped = [d for d in run.diagnostics if "excess following error" in d.message]
    assert len(stopped) == 1 and stopped[0].level == 2
    k = int(np.flatnonzero(run.command_force_n[:, 0] == 0.0)[1])  # step 0 commands 0 too
    assert np.all(run.command_force_n[k:] == 0.0)
