"""The sampled model's integrator against scipy's LSODA at rtol 1e-10, atol 1e-13.

The reference integrates the models' continuous right-hand sides (``derivative``) with the
current-loop lag, restarted at every hold boundary (each period's start and the command switch
after the computation delay). Runs slide in one direction throughout, so that Coulomb friction
is a well-defined function of the state; the friction loads (|xi| in the analytical model, the
blocks' |N_lateral| in the high-fidelity one) do change sign, hundreds of times a second.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from platform_sim.contract import PITCH, ROLL, SCALE_1, YAW
from platform_sim.machine import EmulatedMachine
from platform_sim.model.integrator import current_loop_augmented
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
