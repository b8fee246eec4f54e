"""The identification experiment: a stabilising loop with an injected excitation, checked.

The plant must be excited in closed loop (a free mass drifts away in open loop): a low-gain PDF
servo on the scales holds it, and the excitation is added to its force command
(``servo_controller/laws/excitation.py``), so the bag's commands and scale positions are all
identification needs. Before anything runs, ``check_excitation`` refuses a design that would
not identify what it should: an amplitude near the friction level, sampling too slow for the
highest frequency excited, a predicted travel beyond the limit, or a hold whose sampled loop
on the plant at hand (``reduction.sampled_loop``: exact discretisation, current loop, scale
differencing, computation delay) does not decay within the run. ``stabilising_hold`` picks
the hold for a plant: the default gains, lowered by a factor where their loop does not decay,
or a refusal that names the mode at fault. After the run, ``check_excitation_run`` refuses
data whose motion diverged or whose force saturated, as a bag would show them.
"""
import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import signal

from experiment_runner.design.identify import RunData, travel_and_yaw
from experiment_runner.design.reduction import sampled_loop, scaled_gains, with_period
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
MIN_DECAYS_PER_RUN = 1.0
"""The hold's slowest closed-loop mode must decay at least e-fold per this fraction of the
run: ``spectral radius <= exp(-MIN_DECAYS_PER_RUN T / run length)``. A lightly damped mode
rings but stays bounded (identification reads forces and scales, not the loop); one that
decays more slowly than the run is a marginal loop that friction or a model error tips over."""
HOLD_LOWERING_FACTORS = tuple(2.0 ** (k / 2.0) for k in range(13))
"""Factors (1 to 64, half-octave steps) by which ``stabilising_hold`` lowers the default gains
until the sampled loop decays within the run."""
MAX_PERIOD_GROWTH = 1.5
"""The run's data are refused where the RMS travel or yaw over the last multisine period of a
part exceeds this times that over its second (the first is left to the transient): a steady
periodic response repeats, a growing mode does not."""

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


@dataclass(frozen=True)
class HoldCheck:
    """The sampled loop of a hold on a plant: its slowest mode against the run's limit."""

    spectral_radius: float
    frequency_hz: float  # of the slowest mode (0 for a real pole)
    limit: float
    period_s: float

    @property
    def decays(self) -> bool:
        return self.spectral_radius <= self.limit

    def text(self) -> str:
        rate = np.log(self.spectral_radius) / self.period_s  # 1/s, > 0 growing
        where = f"at {self.frequency_hz:.1f} Hz" if self.frequency_hz > 0.0 else "(real)"
        trend = (f"grows e-fold in {1.0 / rate:.3g} s" if rate > 0.0 else
                 f"decays e-fold in {-1.0 / rate:.3g} s" if rate < 0.0 else "neither grows"
                 " nor decays")
        return (f"sampled spectral radius {self.spectral_radius:.6f} (its slowest mode {where}"
                f" {trend}; at most {self.limit:.6f} decays e-fold within the run)")


def check_hold(loop: PdfParameters, plant: PlantConfig, run_s: float) -> HoldCheck:
    """The hold ``loop``'s sampled loop on ``plant``'s linear part, against a run of
    ``run_s`` (ValueError for a hold the sampled loop does not model)."""
    closed = sampled_loop(loop, plant)
    poles = np.linalg.eigvals(closed.closed)
    slowest = poles[np.argmax(np.abs(poles))]
    period = plant.loop.period_s
    return HoldCheck(spectral_radius=float(np.abs(slowest)),
                     frequency_hz=float(abs(np.angle(slowest)) / (2.0 * np.pi * period)),
                     limit=float(np.exp(-MIN_DECAYS_PER_RUN * period / run_s)),
                     period_s=period)


def run_length_s(excitation: Excitation) -> float:
    """The identification run's length: hold, excite, settle."""
    return excitation.start_s + excitation.duration_s + SETTLE_S


def stabilising_hold(plant: PlantConfig, excitation: Excitation = DEFAULT_EXCITATION
                     ) -> tuple[PdfParameters, str]:
    """The hold for ``plant`` and a line that says which, and why.

    The default gains (``stabilising_loop``) where their sampled loop decays within the run;
    else the same gains lowered by the first of ``HOLD_LOWERING_FACTORS`` that makes it decay
    (a mode the loop's lag de-stabilises is left to the plant's own damping); ValueError if
    none does: a mode the plant does not damp itself grows at any gain.
    """
    default = stabilising_loop(plant.loop.period_s)
    run_s = run_length_s(excitation)
    first = check_hold(default, plant, run_s)
    described = (f"the default hold (PK1V {default.pk1v:g} N/m, PK2V {default.pk2v:g} N s/m on"
                 f" the scales at {plant.loop.period_s * 1e3:g} ms, {plant.fidelity} plant)")
    if first.decays:
        return default, f"hold: {described}: {first.text()}"
    for factor in HOLD_LOWERING_FACTORS[1:]:
        lowered = scaled_gains(default, factor)
        check = check_hold(lowered, plant, run_s)
        if check.decays:
            return lowered, (f"hold: {described} has {first.text()}; lowered by {factor:.3g}"
                             f" (PK1V {lowered.pk1v:.5g}, PK2V {lowered.pk2v:.5g}):"
                             f" {check.text()}")
    raise ValueError(f"no stabilising hold: {described} has {first.text()}, and lowering its"
                     f" gains by up to {HOLD_LOWERING_FACTORS[-1]:g} does not make it decay (the"
                     f" plant's own damping of that mode is too small for the loop's lag at"
                     f" {plant.loop.period_s * 1e3:g} ms); {_shorter_period(plant, run_s)}")


SHORTER_PERIOD_DIVISORS = (2, 4, 8)
"""The shorter excitation periods a refusal tries (the period over these)."""


def _shorter_period(plant: PlantConfig, run_s: float) -> str:
    """What a refusal suggests: the first shorter period at which the default hold decays."""
    for divisor in SHORTER_PERIOD_DIVISORS:
        period = plant.loop.period_s / divisor
        check = check_hold(stabilising_loop(period), with_period(plant, period), run_s)
        if check.decays:
            return (f"at {period * 1e3:g} ms the default hold decays: {check.text()}; excite"
                    f" there if the drive runs that fast (--period)")
    return (f"nor does it at up to {SHORTER_PERIOD_DIVISORS[-1]} times the sampling rate: give"
            f" the plant model that mode's damping")


def excitation_experiment(name: str, plant: PlantConfig,
                          excitation: Excitation = DEFAULT_EXCITATION,
                          loop: PdfParameters | None = None) -> Experiment:
    """The experiment that records an identification run: hold at 0, excite, settle."""
    loop = loop or stabilising_loop(plant.loop.period_s)
    controller = dataclasses.replace(loop, excitation=excitation)
    duration = run_length_s(excitation)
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
    try:
        hold = check_hold(experiment.controller_config(), plant,
                          experiment.steps * experiment.period_s)
    except ValueError as exc:
        problems.append(f"the hold's sampled loop cannot be built: {exc}")
    else:
        if not hold.decays:
            problems.append(f"the hold does not decay within the run on this plant:"
                            f" {hold.text()}")
    return problems


def check_excitation_run(experiment: Experiment, data: RunData) -> list[str]:
    """The ways an identification run's data fall short (empty: fit to identify).

    What a bag shows of a loop that was not held: a force command at the limit (the clipped
    force is no longer the hold's plus the excitation), a travel beyond the predicted margin,
    or a travel or yaw that grows from one multisine period to the next (``MAX_PERIOD_GROWTH``;
    a chirp's response is not periodic, so for it only force and travel are watched).
    """
    controller = experiment.controller_config()
    plant = experiment.plant
    problems = []
    limit = min(controller.force_limit_n, plant.drive.force_limit_n)
    saturated = np.nonzero(np.any(np.abs(data.command_n) >= limit, axis=1))[0]
    if saturated.size:
        problems.append(f"the force command reached the {limit:g} N limit ({saturated.size}"
                        f" samples, first at t = {saturated[0] * data.period_s:.3f} s)")
    geometry = plant.platform
    motion = travel_and_yaw(data.scales_m, geometry.d1_m, geometry.d2_m)
    travel_limit = MAX_TRAVEL_FRACTION * geometry.travel_limit_m
    peak = float(np.max(np.abs(motion[:, 0])))
    if peak > travel_limit:
        problems.append(f"the travel reached {peak * 1e3:.2f} mm, beyond"
                        f" {MAX_TRAVEL_FRACTION:g} of the {geometry.travel_limit_m * 1e3:g} mm"
                        f" limit")
    excitation = data.excitation
    if excitation.kind == "multisine":
        period_samples = round(excitation.multisine_period_s / data.period_s)
        for part in excitation.parts:
            start, end = (round(t / data.period_s) for t in excitation.part_window_s(part))
            periods = (min(end, motion.shape[0]) - start) // period_samples
            if periods < 3:
                continue
            for channel, name in ((0, "travel"), (1, "yaw")):
                second, last = (np.sqrt(np.mean(motion[start + k * period_samples:
                                                       start + (k + 1) * period_samples,
                                                       channel] ** 2))
                                for k in (1, periods - 1))
                if last > MAX_PERIOD_GROWTH * second:
                    problems.append(f"the {name} grew {last / second:.3g}-fold from the second"
                                    f" to the last multisine period of the"
                                    f" {('common', 'differential')[part]} part: the hold"
                                    f" diverges on this plant")
    return problems
