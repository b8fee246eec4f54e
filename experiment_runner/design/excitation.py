"""The identification experiment: a stabilising loop with an injected excitation, checked.

The plant must be excited in closed loop (a free mass drifts away in open loop): a low-gain PDF
servo on the scales holds it, and the excitation is added to its force command
(``servo_controller/laws/excitation.py``), so the bag's commands and scale positions are all
identification needs. Before anything runs, ``check_excitation`` refuses a design that would
not identify what it should: an amplitude near the friction level, sampling too slow for the
highest frequency excited, or a predicted travel beyond the limit.
"""
import dataclasses

import numpy as np
from scipy import signal

from experiment_runner.experiment import Experiment
from experiment_runner.trajectories import TrajectorySpec
from platform_sim.config import PlantConfig
from platform_sim.parameter_spec import flat_parameters
from servo_controller.laws.excitation import Excitation, ExcitationSignal
from servo_controller.laws.pdf import PdfParameters

MIN_FRICTION_RATIO = 20.0
"""The excitation's peak per motor must exceed this times the Coulomb friction share of one
motor, ``W mu_s / 2``: the friction is then a few per cent of the force, a term the fit can
separate, not one that decides the motion."""
MIN_SAMPLES_PER_CYCLE = 2.5
"""Sampling rate over the highest frequency excited (the highest mode of interest)."""
MAX_TRAVEL_FRACTION = 0.5
"""The predicted peak travel may use at most this fraction of the travel limit."""
SETTLE_S = 0.3
"""Rest after the excitation: the loop comes back to rest, so the record ends as it began."""

DEFAULT_EXCITATION = Excitation(
    kind="multisine", injection="force", mode="sequential", amplitude=40.0, f0_hz=2.0,
    f1_hz=300.0, start_s=0.1, duration_s=4.0, ramp_s=0.05, multisine_period_s=0.5,
    multisine_lines=400, seed=1)
"""Two seconds common-mode, then two differential, 2-300 Hz (every 2 Hz line from about 60 Hz
up, log-spaced below): four periods each, the first left to the transient."""


def stabilising_loop(period_s: float) -> PdfParameters:
    """The paper's reduced PDF gains (1600 / -149.56, a critically damped travel near
    3.4 Hz) on the scales: stiff enough to hold the travel, soft enough to leave the plant's
    response to the excitation mostly its own."""
    return PdfParameters(velocity_loop_period_s=period_s, position_loop_period_s=period_s,
                         feedback_source="scales")


def excitation_experiment(name: str, plant: PlantConfig,
                          excitation: Excitation = DEFAULT_EXCITATION,
                          loop: PdfParameters | None = None) -> Experiment:
    """The experiment that records an identification run: hold at 0, excite, settle."""
    loop = loop or stabilising_loop(plant.loop.period_s)
    controller = dataclasses.replace(loop, excitation=excitation)
    duration = excitation.start_s + excitation.duration_s + SETTLE_S
    parameters = {k: v for k, v in flat_parameters(controller).items()
                  if not k.startswith("design_model.")}
    return Experiment(name=name, controller="pdf", plant=plant,
                      controller_parameters=parameters,
                      trajectory=TrajectorySpec(profile="hold", duration_s=duration))


def predicted_peak_travel_m(experiment: Experiment) -> float:
    """Peak travel of the stabilising loop's linear response to the common-mode force.

    ``y(s) / F_sum(s) = 1 / (m s^2 + (b - 2 g PK2V) s + 2 g PK1V)`` on the nominal plant,
    simulated at the control period over the experiment (friction, which only holds the
    platform back, left out).
    """
    loop = experiment.controller_config()
    platform = experiment.plant.platform
    g = loop.velocity_gain_scale
    system = signal.lti([1.0], [platform.mass_kg, platform.air_damping_n_s_m - 2 * g * loop.pk2v,
                                2 * g * loop.pk1v])
    t = np.arange(experiment.steps) * experiment.period_s
    force_sum = 2.0 * ExcitationSignal(loop.excitation).components(t)[:, 0]
    _, travel, _ = signal.lsim(system, force_sum, t)
    return float(np.max(np.abs(travel)))


def check_excitation(experiment: Experiment) -> list[str]:
    """The ways the identification experiment falls short (empty: fit to run)."""
    excitation = experiment.controller_config().excitation
    plant = experiment.plant
    problems = []
    friction_share = plant.platform.weight_n * plant.platform.mu_s / 2.0
    if excitation.amplitude < MIN_FRICTION_RATIO * friction_share:
        problems.append(f"amplitude {excitation.amplitude:g} N is below {MIN_FRICTION_RATIO:g}"
                        f" times one motor's friction share {friction_share:.3g} N")
    sampling_hz = 1.0 / experiment.period_s
    if sampling_hz < MIN_SAMPLES_PER_CYCLE * excitation.f1_hz:
        problems.append(f"sampling at {sampling_hz:g} Hz is below {MIN_SAMPLES_PER_CYCLE:g}"
                        f" times the highest frequency excited, {excitation.f1_hz:g} Hz")
    limit = plant.platform.travel_limit_m
    peak = predicted_peak_travel_m(experiment)
    if peak > MAX_TRAVEL_FRACTION * limit:
        problems.append(f"predicted peak travel {peak * 1e3:.2f} mm exceeds"
                        f" {MAX_TRAVEL_FRACTION:g} of the {limit * 1e3:g} mm limit")
    if excitation.amplitude > plant.drive.force_limit_n:
        problems.append(f"amplitude {excitation.amplitude:g} N is above the drives' force limit"
                        f" {plant.drive.force_limit_n:g} N")
    return problems
