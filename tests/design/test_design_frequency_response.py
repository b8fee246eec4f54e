"""Closed-loop sweeps of the PDF servo: bandwidth and peak against the rigid loop's."""
import numpy as np
import pytest
from scipy import signal

from experiment_runner.design.frequency_response import closed_loop_response, sweep_experiment
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process
from platform_sim.model.parameters import PlatformParameters


def rigid_bandwidth_hz(pk1v: float, pk2v: float) -> float:
    """-3 dB of ``2 PK1V / (m s^2 + (b - 2 PK2V) s + 2 PK1V)``: both loops at Kpos = 0."""
    platform = PlatformParameters()
    f = np.linspace(0.1, 20.0, 200001)
    _, h = signal.freqs([2 * pk1v], [platform.mass_kg, platform.air_damping_n_s_m - 2 * pk2v,
                                     2 * pk1v], 2 * np.pi * f)
    return float(f[np.argmax(np.abs(h) < 10 ** (-3 / 20))])


@pytest.mark.parametrize("loop,amplitude", [("velocity", 0.02), ("position", 1e-3)])
def test_sweep_of_the_reduced_gains_reads_the_rigid_loops_bandwidth(loop, amplitude):
    """On the frictionless analytical plant (the linear theory's); Coulomb friction, a tenth
    of the loop's force at these amplitudes, lowers the measured bandwidth."""
    sweeps = {}
    for mu_s in (0.0, 0.003):
        base = Experiment.from_dict({
            "name": "pdf", "controller": "pdf",
            "plant": {"fidelity": "analytical", "platform": {"mu_s": mu_s}},
            "controller_parameters": {"feedback_source": "scales"}})
        sweep = sweep_experiment(base, loop, 0.5, 50.0, amplitude, 6.0)
        sweeps[mu_s] = closed_loop_response(run_in_process(sweep))
    frictionless = sweeps[0.0]
    assert frictionless.bandwidth_hz == pytest.approx(rigid_bandwidth_hz(1600.0, -149.56),
                                                      rel=0.03)
    assert frictionless.peak[1] < 0.2  # critically damped: no resonance peak
    assert sweeps[0.003].bandwidth_hz < frictionless.bandwidth_hz


def test_a_sweep_needs_the_pdf_servo():
    base = Experiment.from_dict({"name": "smc", "controller": "smc"})
    with pytest.raises(ValueError, match="PDF"):
        sweep_experiment(base, "velocity", 1.0, 10.0, 0.01, 2.0)
