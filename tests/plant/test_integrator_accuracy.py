"""The sampled model's integrator against scipy's LSODA at rtol 1e-10, atol 1e-13.

The reference integrates the models' continuous right-hand sides with the current-loop lag,
restarted at every hold boundary (each period's start and the command switch after the
computation delay). The friction loads (|xi| in the analytical model, the blocks' |N_lateral|
in the high-fidelity one) change sign hundreds of times a second. One run slides in one
direction throughout, so that Coulomb friction is a function of the state (``derivative``);
the others stop, stick, break away and reverse, and their reference is a hybrid one: LSODA
within a friction mode, solve_ivp's event location for the mode changes, and Coulomb's law
with static friction between them (``HybridReference``).
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from platform_sim.contract import PITCH, ROLL, SCALE_1, YAW, Y
from platform_sim.machine import EmulatedMachine
from platform_sim.model.integrator import current_loop_augmented, dip_root, first_root
from platform_sim.model.parameters import DriveParameters, PlatformParameters

PERIOD_S = 1e-3
LEVER_M = 0.1  # angles count as the displacement they give 0.1 m from the centroid


def commands(steps: int) -> np.ndarray:
    """Per-period force commands: a slow push-pull plus a 180 Hz part near the yaw mode."""
    t = np.arange(steps) * PERIOD_S
    slow = 2.0 * np.sin(2 * np.pi * 5 * t)
    return np.column_stack([0.5 + slow + np.sin(2 * np.pi * 180 * t),
                            0.3 + 0.75 * slow + 0.5 * np.sin(2 * np.pi * 120 * t)])


def reference_run(machine: EmulatedMachine, state0: np.ndarray, forces: np.ndarray,
                  delay_s: float) -> np.ndarray:
    model, tau = machine.model, machine.drive.current_loop_time_constant_s
    jacobian = current_loop_augmented(model.linear_plant, tau)[0]
    n = model.n_states

    def rhs(_t, state, command):
        derivative = np.empty_like(state)
        derivative[:n] = model.derivative(state[:n], state[n:])
        derivative[n:] = (command - state[n:]) / tau
        return derivative

    state, previous, states = state0.copy(), np.zeros(2), []
    for k, command in enumerate(forces):
        for start, end, held in ((0.0, delay_s, previous), (delay_s, PERIOD_S, command)):
            if end > start:
                state = solve_ivp(rhs, (k * PERIOD_S + start, k * PERIOD_S + end), state,
                                  method="LSODA", rtol=1e-10, atol=1e-13, args=(held,),
                                  jac=lambda *_: jacobian).y[:, -1]
        previous = command
        states.append(state)
    return np.array(states)


@pytest.mark.parametrize("fidelity", ["analytical", "high_fidelity"])
def test_position_error_against_lsoda_over_one_second_is_below_a_nanometre(fidelity):
    delay_s = 3e-4
    drive = DriveParameters(computation_delay_s=delay_s)
    platform = PlatformParameters(travel_limit_m=1.0)
    machine = EmulatedMachine(fidelity, platform, drive, PERIOD_S)
    assert machine.substeps == 1  # the default
    machine.reset(initial_velocity={"platform_y": 0.05})
    state0 = machine.integrator.state.copy()
    forces = commands(1000)
    sampled = []
    for command in forces:
        machine.advance(command)
        sampled.append(machine.integrator.state.copy())
    reference = reference_run(machine, state0, forces, delay_s)
    output = machine.integrator.output[:SCALE_1 + 2]
    plant, n = machine.model.linear_plant, machine.model.n_states
    assert np.all(reference[:, :n] @ plant.sliding_velocity.T > 0.0)  # one sliding direction
    loads = reference[:, :n] @ plant.friction_load.T + plant.friction_load_offset
    assert np.count_nonzero(np.diff(np.sign(loads), axis=0)) > 100  # many friction kinks
    error = np.abs((np.array(sampled) - reference) @ output.T)
    error[:, [YAW, ROLL, PITCH]] *= LEVER_M
    assert error.max() < 1e-9


class HybridReference:
    """The plant's continuous dynamics with Coulomb friction and rigid static friction.

    Notes
    -----
    Per contact, a mode: sliding (direction +-1, friction ``-sgn capacity``, from the
    model's ``LinearPlant`` description) or stuck (the holding force that keeps its sliding
    velocity at zero, solved from the right-hand side). A sliding contact whose velocity
    reaches zero sticks if every stuck contact's holding force is then within its static
    capacity (``breakaway_factor`` times the sliding one); a stuck contact whose holding force
    reaches it breaks away, sliding the way the force gave up; an overloaded contact (the most
    overloaded first) does the same. LSODA integrates each mode; solve_ivp locates the events.
    """

    def __init__(self, machine: EmulatedMachine, state0: np.ndarray):
        self.plant, self.n = machine.model.linear_plant, machine.model.n_states
        self.tau = machine.drive.current_loop_time_constant_s
        self.jacobian = current_loop_augmented(self.plant, self.tau)[0]
        self.state = state0.copy()
        contacts = self.plant.sliding_velocity.shape[0]
        velocities = self.plant.sliding_velocity @ state0[:self.n]
        self.stuck = velocities == 0.0
        self.direction = np.sign(velocities)
        self.events = {"stick": 0, "reversal": 0, "breakaway": 0}
        assert contacts == len(self.stuck)
        self._set_mode()

    def _set_mode(self) -> None:
        """What the right-hand side needs of the contacts' modes (after every change)."""
        p = self.plant
        sliding = np.where(self.stuck, 0.0, self.direction)[p.friction_contact]
        self._sliding_gain, self._sliding_base = sliding[:, None] * p.friction_load_gain, \
            sliding * p.friction_base
        inputs = p.stick_input[self.stuck]
        self._through = p.friction[:, inputs]
        self._rows = p.sliding_velocity[self.stuck]
        self._solve = (np.linalg.inv(self._rows @ self._through) if self.stuck.any()
                       else np.zeros((0, 0)))
        self._static_gain = p.breakaway_factor * p.friction_load_gain[inputs]
        self._static_base = p.breakaway_factor * p.friction_base[inputs]

    def _free_and_hold(self, state: np.ndarray) -> tuple:
        """(x' with the sliding friction only, the stuck contacts' holding forces, the |loads|)."""
        p, x = self.plant, state[:self.n]
        loads = np.abs(p.friction_load @ x + p.friction_load_offset)
        free = p.state @ x + p.force @ state[self.n:] - p.friction @ (
            self._sliding_base + self._sliding_gain @ loads)
        return free, -self._solve @ (self._rows @ free), loads

    def _static_capacity(self, loads: np.ndarray) -> np.ndarray:
        return self._static_base + self._static_gain @ loads

    def _rhs(self, _t, state, command):
        free, hold, _ = self._free_and_hold(state)
        return np.concatenate([free + self._through @ hold, (command - state[self.n:]) / self.tau])

    def _events(self) -> list:
        """Terminal events: each sliding contact's stop, each stuck one's breakaway."""
        events = []
        for c in range(len(self.stuck)):
            if self.stuck[c]:
                k = int(np.count_nonzero(self.stuck[:c]))
                def breakaway(_t, state, _command, k=k):
                    _, hold, loads = self._free_and_hold(state)
                    return self._static_capacity(loads)[k] - abs(hold[k])
                breakaway.direction = -1.0
            else:
                def breakaway(_t, state, _command, c=c):
                    return self.plant.sliding_velocity[c] @ state[:self.n]
                breakaway.direction = -self.direction[c]
            breakaway.terminal = True
            events.append(breakaway)
        return events

    def _settle(self, state: np.ndarray) -> None:
        """Release the most overloaded stuck contact until the holding forces fit."""
        self._set_mode()
        while self.stuck.any():
            _, hold, loads = self._free_and_hold(state)
            excess = np.abs(hold) - self._static_capacity(loads)
            if excess.max() <= 0.0:
                return
            c = np.flatnonzero(self.stuck)[int(np.argmax(excess))]
            self.stuck[c], self.direction[c] = False, -np.sign(hold[np.argmax(excess)])
            self.events["breakaway"] += 1
            self._set_mode()

    def hold(self, command: np.ndarray, start: float, end: float) -> None:
        """Integrate with the command held over [start, end]."""
        t = start
        while t < end:
            solution = solve_ivp(self._rhs, (t, end), self.state, method="LSODA", rtol=1e-10,
                                 atol=1e-13, args=(command,), events=self._events(),
                                 jac=lambda *_: self.jacobian)
            self.state, t = solution.y[:, -1], solution.t[-1]
            fired = [c for c, times in enumerate(solution.t_events) if times.size]
            if not fired:
                return
            c = fired[0]
            if self.stuck[c]:
                _, hold, _ = self._free_and_hold(self.state)
                k = int(np.count_nonzero(self.stuck[:c]))
                self.stuck[c], self.direction[c] = False, -np.sign(hold[k])
                self.events["breakaway"] += 1
            else:
                self.stuck[c] = True
                breakaways = self.events["breakaway"]
                self._settle(self.state)
                if self.stuck[c]:
                    self.events["stick"] += 1
                else:
                    self.events["reversal"] += 1
                    self.events["breakaway"] = breakaways  # a reversal, not a breakaway
                continue
            self._settle(self.state)


def pd_command(state: np.ndarray, output: np.ndarray, target_m: float, k: int) -> np.ndarray:
    """A travel PD (about 30 Hz, damping 0.7) split d2 : d1, plus a 180 Hz push on motor 1."""
    y, v = output[Y] @ state, output[SCALE_1 + 2 + Y] @ state
    force = 2.5e5 * (target_m - y) - 1860.0 * v
    return force * MOTOR_SPLIT + np.array([0.3 * np.sin(2 * np.pi * 180 * k * PERIOD_S), 0.0])


MOTOR_SPLIT = np.array([0.054, 0.046]) / 0.1  # d2, d1 of the default platform


def stick_slip_commands(steps: int) -> np.ndarray:
    """Open loop: pushes that swell and fade through the friction level at 8 Hz (stick and
    breakaway), a 40 Hz part (reversals) and a yaw-exciting 180 Hz part on motor 1."""
    t = np.arange(steps) * PERIOD_S
    swell = np.sin(2 * np.pi * 8 * t)
    slow = 0.25 * np.sign(swell) * np.abs(swell) ** 3 + 0.2 * np.sin(2 * np.pi * 40 * t)
    return np.column_stack([slow + 0.1 * np.sin(2 * np.pi * 180 * t), slow])


@pytest.mark.parametrize("fidelity", ["analytical", "high_fidelity"])
@pytest.mark.parametrize("loop", ["open", "closed"])
def test_stick_slip_events_are_located_exactly(fidelity, loop):
    """Travel within 1e-9 m and yaw within 1e-10 rad of the hybrid reference over a run with
    many stops, sticks, breakaways and reversals."""
    delay_s, steps = 3e-4, 400
    drive = DriveParameters(computation_delay_s=delay_s)
    machine = EmulatedMachine(fidelity, PlatformParameters(travel_limit_m=1.0), drive, PERIOD_S)
    integrator, output = machine.integrator, machine.integrator.output
    reference = HybridReference(machine, integrator.state.copy())
    open_loop = stick_slip_commands(steps)
    targets = 20e-6 * np.sign(np.sin(2 * np.pi * 5 * np.arange(steps) * PERIOD_S + 0.1))
    previous = np.zeros(2)
    reference_previous = np.zeros(2)
    sampled, expected = [], []
    for k in range(steps):
        if loop == "open":
            command = reference_command = open_loop[k]
        else:
            command = pd_command(integrator.state, output, targets[k], k)
            reference_command = pd_command(reference.state, output, targets[k], k)
        integrator.advance(previous, command, None)
        reference.hold(reference_previous, k * PERIOD_S, k * PERIOD_S + delay_s)
        reference.hold(reference_command, k * PERIOD_S + delay_s, (k + 1) * PERIOD_S)
        previous, reference_previous = command, reference_command
        sampled.append(integrator.state.copy())
        expected.append(reference.state.copy())
    events = reference.events
    assert events["stick"] >= 5 and events["breakaway"] >= 5 and events["reversal"] >= 3, events
    error = np.abs((np.array(sampled) - np.array(expected)) @ output[[Y, YAW]].T)
    assert error[:, 0].max() < 1e-9 and error[:, 1].max() < 1e-10, error.max(axis=0)


def test_the_event_root_finder_returns_the_first_root_to_rounding():
    """``first_root``: the first zero of a cubic with three in the span, to rounding; a root
    at the start (rounding of an event just taken) is divided out; ``dip_root``: the stop of
    a signal that dips through zero and back between first_root's samples."""
    roots = (0.2, 0.5, 0.9)
    cubic = np.polynomial.polynomial.polyfromroots(roots).tolist()
    assert first_root(cubic, -1.0, 1.0, 1.0) == pytest.approx(0.2, abs=1e-15)
    assert first_root(cubic, 1.0, 1.0, 1.0) == 0.0  # already broken at the start
    assert first_root(cubic, -1.0, 0.15, 1.0) is None
    just_taken = [1e-20, 2.0, -1.0]  # g = t (2 - t) plus the rounding of an event
    assert first_root(just_taken, 1.0, 1.0, 1.0, rounding=[1e-15, 0.0, 0.0]) is None
    assert first_root(just_taken, 1.0, 3.0, 1.0, rounding=[1e-15, 0.0, 0.0]) == pytest.approx(2.0)
    touching = np.polynomial.polynomial.polyfromroots([0.45, 0.49]).tolist()  # between samples
    assert first_root(touching, 1.0, 1.0, 1.0) is None
    assert dip_root(touching, 1.0, 1.0, 1.0) == pytest.approx(0.45, abs=1e-15)
    assert dip_root(np.polynomial.polynomial.polyfromroots([0.4j, -0.4j]).real.tolist(),
                    1.0, 1.0, 1.0) is None


def test_a_load_that_crosses_zero_twice_within_a_period_has_both_kinks_located():
    """The analytical platform sliding forward with its yaw (the load of the k_r |xi| and
    k_m |xi| friction terms) oscillating at its 198 Hz mode about an offset just smaller than
    the amplitude: every 5 ms the yaw dips below zero for 0.3 ms and comes back within one
    period, so it has the same sign at both ends of that period. Against LSODA with both
    crossings located as events: travel within 1e-9 m, yaw within 1e-10 rad (the ends' signs
    alone leave 2.6e-8 m)."""
    delay_s, steps, offset_rad = 3e-4, 200, 2e-6
    params = PlatformParameters(travel_limit_m=1.0)
    machine = EmulatedMachine("analytical", params, DriveParameters(computation_delay_s=delay_s),
                              PERIOD_S)
    plant, model, n = machine.model.linear_plant, machine.model, machine.model.n_states
    tau = machine.drive.current_loop_time_constant_s
    stiffness = -plant.state[3, 2]  # (-k_e) / Iz, s^-2
    inertia = params.d2_m / plant.force[3, 1]
    # A travel force that holds the speed against Coulomb friction, a torque for the offset.
    force = np.linalg.solve([[1.0, 1.0], [-params.d1_m, params.d2_m]],
                            [params.weight_n * params.mu_s, offset_rad * stiffness * inertia])
    machine.reset(initial_position={"platform_yaw": 2.02 * offset_rad},
                  initial_velocity={"platform_y": 0.05})
    integrator = machine.integrator
    integrator.state[n:] = force  # the current loop already at the held force
    state = integrator.state.copy()
    jacobian = current_loop_augmented(plant, tau)[0]

    def rhs(_t, x, held):
        return np.concatenate([model.derivative(x[:n], x[n:]), (held - x[n:]) / tau])

    def yaw_crossing(_t, x, _held):
        return x[2]
    yaw_crossing.terminal = True

    crossings, expected, sampled = [], [], []
    for k in range(steps):
        integrator.advance(force, force, None)
        sampled.append(integrator.state.copy())
        t, end = k * PERIOD_S, (k + 1) * PERIOD_S
        while t < end:
            solution = solve_ivp(rhs, (t, end), state, method="LSODA", rtol=1e-10, atol=1e-13,
                                 args=(force,), events=yaw_crossing, jac=lambda *_: jacobian)
            state, t = solution.y[:, -1], solution.t[-1]
            if solution.t_events[0].size and t < end:  # restart just past the kink
                crossings.append(t)
                solution = solve_ivp(rhs, (t, t + 1e-12), state, method="LSODA", rtol=1e-10,
                                     atol=1e-13, args=(force,), jac=lambda *_: jacobian)
                state, t = solution.y[:, -1], solution.t[-1]
        expected.append(state.copy())
    periods = np.floor(np.array(crossings) / PERIOD_S).astype(int)
    assert len(crossings) >= 60 and np.count_nonzero(np.diff(periods) == 0) >= 20, crossings
    output = integrator.output[[Y, YAW]]
    error = np.abs((np.array(sampled) - np.array(expected)) @ output.T)
    assert error[:, 0].max() < 1e-9 and error[:, 1].max() < 1e-10, error.max(axis=0)
