"""The paper's experiments as named recipes, and the figures that show them (no rclpy).

Every run is an ``Experiment`` the runner executes through the graph in lockstep. The lockstep
period is the fastest controller loop in the run: the PDF's velocity loop, or the SMC, both at
``PaperSettings.period_s``. What the paper leaves open is fixed here, once
for all runs:

- two benches, as in the paper's workflow (design on the analytical model, verify on the
  solid model): the design bench is the analytical model with an ideal sampled loop (no
  computation delay, true state); the solid bench is the high-fidelity model behind a digital
  drive, whose command computed from the state at step k acts from k + 1
  (``computation_delay_s`` = one period), with the PDF, a commercial drive's loop (paper
  Sec. 8), measuring its two linear scales (velocity by differencing);
- the SMC always measures the true state (paper Sec. 1: "all the states are available in the
  simulation environment"); the PDF's gains are per motor (notes section 3);
- the open-loop comparison of the two models (paper Sec. 6) drives both with the same
  open-loop force (the PDF node with zero gains and only its acceleration feed-forward) from
  the same initial yaw, without delay on either, so that only the models differ;
- two sensitivity runs that are not in the paper isolate what the solid bench adds: the SMC
  without the computation delay, the paper-literal PDF on the true state;
- the cyclic move also runs the PDF as FANUC drives are run (``fanuc_practice``): the same
  PK1V / PK2V, with a position loop and full position, velocity-loop and acceleration
  feed-forward; the cyclic claims are judged on the paper-literal and the practice runs apart;
- for every claim that does not hold, a counter-experiment (``COUNTER_EXPERIMENTS``) removes
  the cause its explanation names, and only that, and the claim is measured on it by the same
  rule: the report prints an explanation only where its counter-experiment confirms it;
- step size, initial offsets, payloads and the cyclic move are ``PaperSettings`` fields.

The number of steps of each run is explicit (``Experiment.steps``) and ``PaperSettings.scaled``
stretches or shrinks every record at once, so the set fits a time budget: ``estimate_wall_s``
says how long the graph will take at the measured cost per step and per start-up.
"""
import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from experiment_runner.analysis import figures
from experiment_runner.analysis.claims import CounterExperiment, Prediction
from experiment_runner.design.reduction import reduce_smc_to_pdf
from experiment_runner.experiment import Experiment
from experiment_runner.trajectories import TrajectorySpec
from platform_sim.config import LoopConfig, PlantConfig
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from servo_controller.laws.smc import SmcParameters

PAPER_PK1V, PAPER_PK2V = 13800.0, -1290.0  # Sec. 8, from the reduction of the SMC
REDUCED_PK1V, REDUCED_PK2V = 1600.0, -149.56  # Sec. 8, "a proportional reduction"
SMC_GAINS_K1 = (32.0, 64.0, 50.0, 40.0)  # Sec. 6, in the paper's order
CHOSEN_K1 = 40.0  # "This then becomes the setup for the following analysis."

# Measured on this 2-core machine (graph.py's loop, zstd bags): the cost of one lockstep step
# and of starting and stopping one graph. Only for the estimate printed before a run.
WALL_PER_STEP_S = 0.8e-3
WALL_PER_START_S = 2.0


@dataclass(frozen=True)
class PaperSettings:
    """The knobs of the paper's experiments (SI units); the paper gives none of these."""

    period_s: float = 1e-3  # the lockstep period: the controllers' fastest loop
    computation_delay_s: float = 1e-3  # one period: the digital drive of the module docstring
    step_amplitude_m: float = 0.01  # step responses: 2 % band = 200 µm, beyond the friction
    #                                 dead band of the loops without integral action
    step_start_s: float = 0.05
    step_record_s: float = 1.0  # after the step: settling (~0.4 s) plus a steady window
    initial_travel_m: float = -0.01  # initial-condition responses: the platform starts here
    initial_yaw_rad: float = 1e-4  # ... and yawed by this, the reference holding zero
    initial_record_s: float = 1.0
    light_payload_kg: float = 2.0  # Fig. 11; the designs keep the nominal (unloaded) model
    heavy_payload_kg: float = 5.0
    cyclic_amplitude_m: float = 0.03  # Fig. 20: "a 30 mm cyclic motion"
    cycle_period_s: float = 1.0
    cycles: int = 2
    cyclic_shape: str = "cycloid"
    cyclic_dwell_s: float = 0.1
    cyclic_settle_s: float = 0.3
    open_loop_amplitude_m: float = 0.01  # Sec. 6: the open-loop move of both models
    open_loop_cycle_period_s: float = 0.5
    open_loop_initial_yaw_rad: float = 2e-5
    # The FANUC-practice drive for the cyclic move, fixed before any run. Position loop: the
    # cascade rule, a quarter of the velocity loop's bandwidth. The I-P velocity loop
    # PK1V / (m_i s^2 - PK2V s + PK1V) on m_i = m/2 has its -3 dB point at 13.8 1/s with the
    # reduced and 11.0 1/s with the paper's gains, so Kpos = 3 1/s for both (closed-loop
    # poles -28, -9, -5 1/s and -358, -5.5 +- 1.8j 1/s: no overshoot to speak of). Feed-forward
    # 100 % on all three paths, as a drive that follows an interpolated path is set up: the
    # move command into the velocity command (FANUC feed-forward coefficient), the reference
    # velocity into the velocity loop (no I-P lag) and the reference acceleration times each
    # motor's share of the design model's mass into the force (FANUC velocity feed-forward
    # coefficient).
    practice_position_gain_per_s: float = 3.0

    def scaled(self, factor: float) -> "PaperSettings":
        """Every record ``factor`` times as long (cycles rounded, at least one)."""
        if factor <= 0:
            raise ValueError(f"budget: the factor must be positive, got {factor}")
        return dataclasses.replace(
            self, step_record_s=self.step_record_s * factor,
            initial_record_s=self.initial_record_s * factor,
            cyclic_settle_s=self.cyclic_settle_s * factor,
            cycles=max(1, round(self.cycles * factor)))

    def with_overrides(self, overrides: Mapping[str, str]) -> "PaperSettings":
        """Fields set from text (``--set name=value``), converted to the field's type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        changes: dict[str, Any] = {}
        for name, text in overrides.items():
            if name not in fields:
                raise ValueError(f"{name}: no such setting; known: {', '.join(fields)}")
            changes[name] = type(getattr(self, name))(text)
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Recipe:
    """One experiment of the paper: what it reproduces, and the runs it is compared with."""

    experiment: Experiment
    label: str  # in figure legends
    purpose: str
    baselines: tuple[str, ...] = ()  # summarised with difference_from these runs

    @property
    def name(self) -> str:
        return self.experiment.name


@dataclass(frozen=True)
class FigureRecipe:
    """One PNG: a plot function of ``analysis.figures`` over some of the recipes' runs."""

    file_name: str
    plot: Callable[..., Any]
    experiments: tuple[str, ...]
    caption: str
    options: dict = field(default_factory=dict)


def smc_reduction(smc: SmcParameters) -> dict[str, Any]:
    """The SMC's reduction to PDF gains (paper Sec. 8, ``design.reduction``) as the claims read
    it: the mean of the two motors' gains, the gain pair a commercial drive takes."""
    reduction = reduce_smc_to_pdf(smc)
    return {"pk1v": reduction.pk1v_mean, "pk2v": reduction.pk2v_mean,
            "design_mass_kg": smc.design_model.mass_kg,
            "pk1v_per_motor": reduction.pk1v.tolist(), "pk2v_per_motor": reduction.pk2v.tolist(),
            "dropped_yaw_stiffness_n_m_rad": reduction.dropped_yaw_stiffness,
            "pdf_yaw_stiffness_n_m_rad": reduction.pdf_yaw_stiffness}


def at_paper_mass(smc: SmcParameters) -> SmcParameters:
    """``smc`` with its design model's mass the one the paper's PK1V implies (PK1V is
    proportional to m): a payload makes up the difference."""
    model = smc.design_model
    mass = model.mass_kg * 13800.0 / reduce_smc_to_pdf(smc).pk1v_mean
    return dataclasses.replace(smc, design_model=dataclasses.replace(
        model, payload_mass_kg=model.payload_mass_kg + mass - model.mass_kg))


@dataclass(frozen=True)
class Bench:
    """Where a run's loop is closed: the plant model, and what the drive between adds."""

    fidelity: str
    computation_delay_s: float
    pdf_feedback: str  # what the PDF measures; the SMC always measures the true state


def design_bench(settings: PaperSettings) -> Bench:
    """The designer's simulation: analytical model, no computation delay, true state."""
    return Bench("analytical", 0.0, "true_state")


def solid_bench(settings: PaperSettings) -> Bench:
    """The solid model with a digital drive: computation delay, the PDF on its scales."""
    return Bench("high_fidelity", settings.computation_delay_s, "scales")


def fanuc_practice(settings: PaperSettings) -> dict[str, float]:
    """The PDF options a FANUC drive is run with (see PaperSettings), to add to PK1V / PK2V."""
    return {"position_gain_per_s": settings.practice_position_gain_per_s,
            "velocity_feedforward": 1.0, "velocity_loop_feedforward": 1.0,
            "acceleration_feedforward": 1.0}


def _experiment(name: str, settings: PaperSettings, bench: Bench, controller: str,
                parameters: dict[str, Any], trajectory: TrajectorySpec,
                **plant_changes: Any) -> Experiment:
    if controller == "pdf":
        period = settings.period_s
        parameters = {"feedback_source": bench.pdf_feedback, "velocity_loop_period_s": period,
                      "position_loop_period_s": period, **parameters}
    else:
        parameters = {"feedback_source": "true_state", **parameters}
    drive = DriveParameters(computation_delay_s=bench.computation_delay_s)
    plant = PlantConfig(fidelity=bench.fidelity, loop=LoopConfig(period_s=settings.period_s),
                        drive=drive, **plant_changes)
    return Experiment(name, controller, plant, parameters, trajectory)


def _loaded(payload_kg: float) -> PlatformParameters:
    return PlatformParameters(payload_mass_kg=payload_kg)


def _step(settings: PaperSettings) -> TrajectorySpec:
    return TrajectorySpec(profile="step", amplitude_m=settings.step_amplitude_m,
                          start_s=settings.step_start_s, settle_s=settings.step_record_s)


def _hold(settings: PaperSettings) -> TrajectorySpec:
    return TrajectorySpec(profile="hold", start_s=0.0, duration_s=settings.initial_record_s)


def _cyclic(settings: PaperSettings) -> TrajectorySpec:
    return TrajectorySpec(profile="cyclic", shape=settings.cyclic_shape,
                          amplitude_m=settings.cyclic_amplitude_m,
                          cycle_period_s=settings.cycle_period_s, cycles=settings.cycles,
                          dwell_s=settings.cyclic_dwell_s, settle_s=settings.cyclic_settle_s)


def _open_loop_recipes(s: PaperSettings) -> list[Recipe]:
    """Sec. 6: both models, the same initial yaw and the same open-loop force (the PDF node
    with zero gains and only its acceleration feed-forward), no computation delay on either,
    so that only the models differ."""
    feed_forward_only = {"pk1v": 0.0, "pk2v": 0.0, "acceleration_feedforward": 1.0,
                         "velocity_feedforward": 0.0, "allow_unstable_design": True}
    move = TrajectorySpec(profile="cyclic", shape=s.cyclic_shape,
                          amplitude_m=s.open_loop_amplitude_m,
                          cycle_period_s=s.open_loop_cycle_period_s, cycles=1,
                          dwell_s=s.cyclic_dwell_s, settle_s=s.cyclic_settle_s)
    recipes = []
    for fidelity in ("analytical", "high_fidelity"):
        bench = Bench(fidelity, 0.0, "true_state")
        recipes.append(Recipe(
            _experiment(f"open_loop_{fidelity}", s, bench, "pdf", feed_forward_only, move,
                        initial_platform_yaw_rad=s.open_loop_initial_yaw_rad),
            f"open loop, {fidelity.replace('_', '-')}",
            "Open loop (acceleration feed-forward force only), the same initial conditions "
            "on both models (Sec. 6)",
            baselines=("open_loop_analytical",) if fidelity == "high_fidelity" else ()))
    return recipes


def _smc_recipes(s: PaperSettings) -> list[Recipe]:
    solid = solid_bench(s)
    recipes = []
    for k1 in SMC_GAINS_K1:
        gains = {"k1": k1}
        recipes.append(Recipe(
            _experiment(f"smc_k{k1:g}_high_fidelity", s, solid, "smc", gains, _step(s)),
            f"SMC K1 = {k1:g}", f"SMC step response, K1 = {k1:g}, solid model (Sec. 6, "
            "Fig. 12)"))
        recipes.append(Recipe(
            _experiment(f"smc_k{k1:g}_initial_high_fidelity", s, solid, "smc", gains, _hold(s),
                        initial_platform_y_m=s.initial_travel_m,
                        initial_platform_yaw_rad=s.initial_yaw_rad),
            f"SMC K1 = {k1:g}, initial condition",
            f"SMC initial-condition response, K1 = {k1:g}, solid model (Figs. 6-10)"))
    chosen = {"k1": CHOSEN_K1}
    recipes.append(Recipe(
        _experiment("smc_k40_analytical", s, design_bench(s), "smc", chosen, _step(s)),
        "SMC K1 = 40, analytical", "SMC step response on the design (analytical) model"))
    for k1 in SMC_GAINS_K1:
        recipes.append(Recipe(
            _experiment(f"smc_k{k1:g}_no_delay_high_fidelity", s,
                        dataclasses.replace(solid, computation_delay_s=0.0), "smc", {"k1": k1},
                        _step(s)),
            f"SMC K1 = {k1:g}, no computation delay",
            f"Sensitivity and counter-experiment (not in the paper): the SMC, K1 = {k1:g}, on "
            "the solid model without the drive's computation delay"))
    for load, payload in (("light", s.light_payload_kg), ("heavy", s.heavy_payload_kg)):
        recipes.append(Recipe(
            _experiment(f"smc_payload_{load}", s, solid, "smc", chosen, _step(s),
                        platform=_loaded(payload)),
            f"SMC, payload {payload:g} kg",
            f"SMC step response with a {payload:g} kg payload, nominal design (Fig. 11)",
            baselines=("smc_k40_high_fidelity",)))
    return recipes


def _pdf_recipes(s: PaperSettings) -> list[Recipe]:
    gain_sets = {"paper": (PAPER_PK1V, PAPER_PK2V), "reduced": (REDUCED_PK1V, REDUCED_PK2V)}
    recipes = []
    for tag, (pk1v, pk2v) in gain_sets.items():
        for bench in (solid_bench(s), design_bench(s)):
            recipes.append(Recipe(
                _experiment(f"pdf_{tag}_{bench.fidelity}", s, bench, "pdf",
                            {"pk1v": pk1v, "pk2v": pk2v}, _step(s)),
                f"PDF {pk1v:g} / {pk2v:g}, {bench.fidelity.replace('_', '-')}",
                f"PDF step response, PK1V = {pk1v:g}, PK2V = {pk2v:g}, {bench.fidelity} "
                "(Figs. 15-19)"))
    recipes.append(Recipe(
        _experiment("pdf_paper_true_state_high_fidelity", s,
                    dataclasses.replace(solid_bench(s), pdf_feedback="true_state"), "pdf",
                    {"pk1v": PAPER_PK1V, "pk2v": PAPER_PK2V}, _step(s)),
        "PDF 13800 / -1290, true-state feedback",
        "Sensitivity (not in the paper): the paper-literal PDF gains on the solid model "
        "measuring the true state instead of the scales"))
    recipes.append(Recipe(
        _experiment("pdf_reduced_payload_heavy", s, solid_bench(s), "pdf",
                    {"pk1v": REDUCED_PK1V, "pk2v": REDUCED_PK2V}, _step(s),
                    platform=_loaded(s.heavy_payload_kg)),
        f"PDF reduced, payload {s.heavy_payload_kg:g} kg",
        f"Reduced PDF step response with a {s.heavy_payload_kg:g} kg payload (Sec. 8: "
        "robustness)",
        baselines=("pdf_reduced_high_fidelity",)))
    recipes.append(Recipe(
        _experiment("pdf_reduced_frictionless_high_fidelity", s, solid_bench(s), "pdf",
                    {"pk1v": REDUCED_PK1V, "pk2v": REDUCED_PK2V}, _step(s),
                    platform=PlatformParameters(mu_s=0.0)),
        "PDF reduced, no friction",
        "Counter-experiment (not in the paper): the reduced PDF step on the solid model "
        "without Coulomb friction"))
    fast = faster_pole_gains()
    recipes.append(Recipe(
        _experiment("pdf_fast_pole_high_fidelity", s, solid_bench(s), "pdf", fast, _step(s)),
        f"PDF {fast['pk1v']:.4g} / {fast['pk2v']:.4g}",
        "Counter-experiment (not in the paper): the reduced gains scaled to a critically "
        f"damped double pole whose linear 2 % settling is {FAST_POLE_SETTLING_S:g} s, solid "
        "model"))
    return recipes


CRITICAL_SETTLING_FACTOR = 5.834  # (1 + x) exp(-x) = 0.02: critically damped 2 % settling x / w
FAST_POLE_SETTLING_S = 0.2  # the paper's "about 0.2 s"


def reduced_double_pole_rad_s() -> float:
    """w of the reduced gains' critically damped travel pole, sqrt(2 PK1V / m)."""
    return math.sqrt(2 * REDUCED_PK1V / PlatformParameters().mass_kg)


def faster_pole_gains() -> dict[str, float]:
    """The reduced gains with their double pole moved (damping kept) to where its linear 2 %
    settling is FAST_POLE_SETTLING_S: PK1V by q^2, PK2V by q."""
    q = CRITICAL_SETTLING_FACTOR / FAST_POLE_SETTLING_S / reduced_double_pole_rad_s()
    return {"pk1v": REDUCED_PK1V * q * q, "pk2v": REDUCED_PK2V * q}


def _cyclic_recipes(s: PaperSettings) -> list[Recipe]:
    solid = solid_bench(s)
    paper_gains = {"pk1v": PAPER_PK1V, "pk2v": PAPER_PK2V}
    reduced_gains = {"pk1v": REDUCED_PK1V, "pk2v": REDUCED_PK2V}
    practice = fanuc_practice(s)
    no_lag = {"velocity_loop_feedforward": 1.0}
    true_state = dataclasses.replace(solid, pdf_feedback="true_state")
    runs = (("cyclic_smc", solid, "smc", {"k1": CHOSEN_K1}, "SMC K1 = 40, solid model"),
            ("cyclic_pdf_paper", solid, "pdf", paper_gains,
             "PDF 13800 / -1290 (the reduced SMC), solid model"),
            ("cyclic_pdf_reduced", solid, "pdf", reduced_gains,
             "PDF 1600 / -149.56, solid model"),
            ("cyclic_pdf_reduced_analytical", design_bench(s), "pdf", reduced_gains,
             "PDF 1600 / -149.56, analytical"),
            ("cyclic_pdf_paper_practice", solid, "pdf", {**paper_gains, **practice},
             "PDF 13800 / -1290, FANUC practice, solid model"),
            ("cyclic_pdf_reduced_practice", solid, "pdf", {**reduced_gains, **practice},
             "PDF 1600 / -149.56, FANUC practice, solid model"),
            # counter-experiments (not in the paper): one cause removed each
            ("cyclic_pdf_paper_true_state", true_state, "pdf", paper_gains,
             "PDF 13800 / -1290, true-state feedback"),
            ("cyclic_pdf_paper_velocity_loop_ff", solid, "pdf", {**paper_gains, **no_lag},
             "PDF 13800 / -1290, velocity-loop feed-forward"),
            ("cyclic_pdf_reduced_velocity_loop_ff", solid, "pdf", {**reduced_gains, **no_lag},
             "PDF 1600 / -149.56, velocity-loop feed-forward"),
            ("cyclic_pdf_paper_practice_true_state", true_state, "pdf",
             {**paper_gains, **practice}, "PDF 13800 / -1290, FANUC practice, true state"),
            ("cyclic_pdf_reduced_practice_frictionless", solid, "pdf",
             {**reduced_gains, **practice}, "PDF 1600 / -149.56, FANUC practice, no friction",
             PlatformParameters(mu_s=0.0)))
    return [Recipe(_experiment(name, s, bench, controller, gains, _cyclic(s),
                               platform=platform[0] if platform else PlatformParameters()),
                   label, f"{s.cyclic_amplitude_m * 1e3:g} mm cyclic motion, {label} (Fig. 20)")
            for name, bench, controller, gains, label, *platform in runs]


def paper_recipes(settings: PaperSettings = PaperSettings()) -> list[Recipe]:
    """Every experiment of the paper, in the order they are run."""
    return [*_open_loop_recipes(settings), *_smc_recipes(settings), *_pdf_recipes(settings),
            *_cyclic_recipes(settings)]


def describe_trajectory(trajectory: TrajectorySpec) -> str:
    """The move in words, for the report."""
    record = f"{trajectory.total_duration_s:g} s record"
    if trajectory.profile == "step":
        return (f"step of {trajectory.amplitude_m * 1e3:g} mm at {trajectory.start_s:g} s, "
                f"{record}")
    if trajectory.profile == "hold":
        return f"reference held at 0 from the initial condition, {record}"
    return (f"{trajectory.cycles} {trajectory.shape} cycles of {trajectory.amplitude_m * 1e3:g}"
            f" mm, {trajectory.cycle_period_s:g} s each plus {trajectory.dwell_s:g} s dwells at"
            f" the ends, from {trajectory.start_s:g} s, {record}")


def select(recipes: list[Recipe], names: list[str] | None) -> list[Recipe]:
    """The recipes named (all if none); ValueError naming an unknown one."""
    if not names:
        return recipes
    known = {recipe.name: recipe for recipe in recipes}
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"no such experiment: {', '.join(unknown)}; known: "
                         f"{', '.join(known)}")
    return [known[name] for name in names]


def estimate_wall_s(recipes: list[Recipe]) -> float:
    """Wall time of the graph runs at the measured cost per step and per start-up."""
    return sum(WALL_PER_START_S + WALL_PER_STEP_S * r.experiment.steps for r in recipes)


# The claims' default experiments (analysis.claims.DEFAULT_EXPERIMENTS) with the runs these
# recipes make instead: the unloaded runs are the nominal ones, not repeated under other names.
CLAIM_EXPERIMENTS = {
    "smc_loading_insensitive": ("smc_k40_high_fidelity", "smc_payload_light",
                                "smc_payload_heavy"),
    "pdf_less_robust": ("pdf_reduced_high_fidelity", "pdf_reduced_payload_heavy",
                        "smc_k40_high_fidelity", "smc_payload_heavy"),
}


def paper_figures() -> list[FigureRecipe]:
    """One PNG per figure of the paper (Figs. 6-8, 9, 10, 11, 12, 15-19, 20; Sec. 6)."""
    smc_k40 = ("smc_k40_initial_high_fidelity", "smc_k40_high_fidelity")
    initial = tuple(f"smc_k{k1:g}_initial_high_fidelity" for k1 in SMC_GAINS_K1)
    steps = tuple(f"smc_k{k1:g}_high_fidelity" for k1 in SMC_GAINS_K1)
    pdf = ("pdf_reduced_high_fidelity", "pdf_paper_high_fidelity")
    return [
        FigureRecipe("sec6_model_comparison.png", figures.plot_model_comparison,
                     ("open_loop_analytical", "open_loop_high_fidelity"),
                     "Open-loop runs of the analytical and the solid model (Sec. 6)"),
        FigureRecipe("fig06-08_smc_centroid.png", figures.plot_centroid, smc_k40,
                     "SMC K1 = 40: centroid in x, y, z (Figs. 6-8)"),
        FigureRecipe("fig09_smc_angles.png", figures.plot_angles, smc_k40,
                     "SMC K1 = 40: rotations about x, y, z (Fig. 9)"),
        FigureRecipe("fig10_smc_phase_portraits.png", figures.plot_phase_portraits, initial,
                     "SMC initial-condition responses, K1 = 32, 64, 50, 40: phase portraits "
                     "(Fig. 10)"),
        FigureRecipe("fig11_smc_loading.png", figures.plot_loading_comparison,
                     ("smc_k40_high_fidelity", "smc_payload_light", "smc_payload_heavy"),
                     "SMC K1 = 40 with different payloads (Fig. 11)"),
        FigureRecipe("fig12_smc_gains.png", figures.plot_gain_comparison, steps,
                     "SMC step responses, K1 = 32, 64, 50, 40 (Fig. 12)"),
        FigureRecipe("fig15_pdf_paper_phase_portrait.png", figures.plot_phase_portraits,
                     ("pdf_paper_high_fidelity", "pdf_paper_true_state_high_fidelity"),
                     "PDF PK1V = 13800, PK2V = -1290: phase portrait (Fig. 15)",
                     {"paper_figure": "Fig. 15"}),
        FigureRecipe("fig16_pdf_reduced_phase_portrait.png", figures.plot_phase_portraits,
                     ("pdf_reduced_high_fidelity",),
                     "PDF PK1V = 1600, PK2V = -149.56: phase portrait (Fig. 16)",
                     {"paper_figure": "Fig. 16"}),
        FigureRecipe("fig17_pdf_step_responses.png", figures.plot_step_responses,
                     (*pdf, "pdf_reduced_analytical", "pdf_paper_analytical"),
                     "PDF step responses, both gain sets, both models (Fig. 17)"),
        FigureRecipe("fig18_pdf_centroid.png", figures.plot_centroid, pdf,
                     "PDF: centroid in x, y, z (Fig. 18)", {"paper_figure": "Fig. 18"}),
        FigureRecipe("fig19_pdf_angles.png", figures.plot_angles, pdf,
                     "PDF: rotations about x, y, z (Fig. 19)", {"paper_figure": "Fig. 19"}),
        FigureRecipe("fig20_cyclic_comparison.png", figures.plot_cyclic_comparison,
                     ("cyclic_smc", "cyclic_pdf_paper", "cyclic_pdf_reduced",
                      "cyclic_pdf_reduced_analytical", "cyclic_pdf_paper_practice",
                      "cyclic_pdf_reduced_practice"),
                     "30 mm cyclic motion, the paper-literal runs and the PDF as FANUC drives "
                     "are run (position loop, velocity-loop and acceleration feed-forward): "
                     "tracking error, force command and its spectrum (Fig. 20)"),
    ]


def _cyclic_peaks(settings: PaperSettings) -> tuple[float, float]:
    """Peak speed and acceleration of the cyclic move's strokes (cycloid: 4 A / P and
    8 pi A / P^2, a stroke lasting half a cycle)."""
    a, p = settings.cyclic_amplitude_m, settings.cycle_period_s
    return 4 * a / p, 8 * math.pi * a / p ** 2


def _friction_dead_band_m(pk1v: float) -> float:
    """Where a loop without integral action sticks: the breakaway friction over the two motors'
    position stiffness 2 PK1V (kvff = 1)."""
    platform = PlatformParameters()
    return platform.breakaway_friction_factor * platform.weight_n * platform.mu_s / (2 * pk1v)


def counter_experiments() -> dict[str, tuple[CounterExperiment, ...]]:
    """Per claim, the runs that remove the cause its explanation names, and only that."""
    no_delay = {f"smc_k{k1:g}_high_fidelity": f"smc_k{k1:g}_no_delay_high_fidelity"
                for k1 in SMC_GAINS_K1}
    return {
        "smc_k32_k40_better": (CounterExperiment(
            "the computation delay (the yaw limit cycle that sets the x vibration of all four "
            "gains alike)", no_delay),),
        "smc_rotation_vibration": (CounterExperiment(
            "the computation delay",
            {"smc_k40_high_fidelity": "smc_k40_no_delay_high_fidelity"}),),
        "reduction_gains": (CounterExperiment(
            "our plant's mass: the reduction on the mass the paper's PK1V implies (PK2V is "
            "then an independent check)", {"reduction": "reduction_at_paper_mass"}),),
        "pdf_reduced_settling": (
            CounterExperiment("Coulomb friction",
                              {"pdf_reduced_high_fidelity":
                               "pdf_reduced_frictionless_high_fidelity"}),
            CounterExperiment("the slow double pole (gains scaled to a pole settling in "
                              f"{FAST_POLE_SETTLING_S:g} s, damping kept)",
                              {"pdf_reduced_high_fidelity": "pdf_fast_pole_high_fidelity"})),
        "cyclic_smc_chatters": (CounterExperiment(
            "the paper-gain PDF's limit cycle on its scales (true-state feedback)",
            {"cyclic_pdf_paper": "cyclic_pdf_paper_true_state"}),),
        "cyclic_pdf_reduced_best": (CounterExperiment(
            "the I-P lag (velocity-loop feed-forward 1 in both PDF runs)",
            {"cyclic_pdf_reduced": "cyclic_pdf_reduced_velocity_loop_ff",
             "cyclic_pdf_paper": "cyclic_pdf_paper_velocity_loop_ff"}),),
        "cyclic_smc_chatters_practice": (CounterExperiment(
            "the paper-gain PDF's limit cycle on its scales (true-state feedback)",
            {"cyclic_pdf_paper_practice": "cyclic_pdf_paper_practice_true_state"}),),
        "cyclic_pdf_reduced_best_practice": (CounterExperiment(
            "Coulomb friction under the reduced PDF",
            {"cyclic_pdf_reduced_practice": "cyclic_pdf_reduced_practice_frictionless"}),),
    }


def claim_predictions(settings: PaperSettings) -> dict[str, tuple[Prediction, ...]]:
    """Per claim, the numbers its explanation states, to compare with what the bags measure
    (our tolerance 10 %, or an upper bound)."""
    smc = SmcParameters(k1=CHOSEN_K1)
    sliding_settling = math.log(50.0) / -smc.sliding_pole_travel  # one real pole, 2 % band
    linear_settling = CRITICAL_SETTLING_FACTOR / reduced_double_pole_rad_s()
    peak_speed, peak_acceleration = _cyclic_peaks(settings)
    mass = PlatformParameters().mass_kg
    settling, worst_error = ("travel", "settling_time_s"), ("tracking", "max_abs_m")
    return {
        "smc_k32_k40_better": tuple(
            Prediction(f"settling of K1 = {k1:g} from the sliding pole, ln(50) / lambda1",
                       sliding_settling, "s", f"smc_k{k1:g}_high_fidelity", settling, 0.05)
            for k1 in (32, 64)),
        "pdf_reduced_settling": (
            Prediction("linear 2 % settling of the reduced double pole", linear_settling, "s",
                       "pdf_reduced_frictionless_high_fidelity", settling),
            Prediction("friction dead band (final travel error)",
                       _friction_dead_band_m(REDUCED_PK1V), "m", "pdf_reduced_high_fidelity",
                       ("tracking", "steady_state_error_m"), bound=True),
            Prediction("linear 2 % settling of the faster double pole", FAST_POLE_SETTLING_S,
                       "s", "pdf_fast_pole_high_fidelity", settling)),
        "cyclic_pdf_reduced_best": (
            Prediction("I-P lag at the peak speed, |PK2V| v / PK1V",
                       abs(REDUCED_PK2V) / REDUCED_PK1V * peak_speed, "m",
                       "cyclic_pdf_reduced", worst_error, bound=True),
            Prediction("with the velocity-loop feed-forward, the acceleration lag "
                       "m r'' / (2 PK1V) at the peak acceleration",
                       mass * peak_acceleration / (2 * REDUCED_PK1V), "m",
                       "cyclic_pdf_reduced_velocity_loop_ff", worst_error, bound=True)),
        "cyclic_pdf_reduced_best_practice": (
            Prediction("friction dead band of the reduced gains", _friction_dead_band_m(
                REDUCED_PK1V), "m", "cyclic_pdf_reduced_practice", worst_error, bound=True),),
    }


def claim_explanations(settings: PaperSettings) -> dict[str, str]:
    """Why a claim can fail on this model, from the model and the settings (nothing measured).

    The report shows a text only beside a claim that does not hold and only where one of its
    ``counter_experiments`` (the cause removed) makes it hold; ``claim_predictions`` are the
    numbers in these texts, set beside the bags'.
    """
    platform = PlatformParameters()
    smc = SmcParameters(k1=CHOSEN_K1)
    reduction = reduce_smc_to_pdf(smc)
    design = reduction.design
    m, lam = platform.mass_kg, -smc.sliding_pole_travel
    per_kg = reduction.pk1v_mean / m  # the reduced PK1V is proportional to the moving mass
    paper_mass = at_paper_mass(smc)
    at_paper = reduce_smc_to_pdf(paper_mass)
    omega = reduced_double_pole_rad_s()
    fast = faster_pole_gains()
    peak_speed, peak_acceleration = _cyclic_peaks(settings)
    lag = abs(REDUCED_PK2V) / REDUCED_PK1V * peak_speed
    dead_band = _friction_dead_band_m(REDUCED_PK1V)
    return {
        "reduction_gains": (
            f"The reduced PK1V, m K1 lambda1 / (2 phi1), is {per_kg:.1f} N/m per kg of moving "
            f"mass for K1 = {smc.k1:g}, lambda1 = {lam:g} 1/s, phi1 = {smc.phi1:g} m/s; the "
            f"plant's m = {m:.4g} kg (its plate's geometry and density) gives "
            f"{reduction.pk1v_mean:.0f}. At m = {paper_mass.design_model.mass_kg:.4g} kg, "
            f"where PK1V is the paper's 13800, the same algebra gives PK2V = "
            f"{at_paper.pk2v_mean:.5g}, the paper's -1290 at its three figures: the whole "
            "difference is the mass, which the paper does not give."),
        "smc_k32_k40_better": (
            f"Inside the boundary layer the SMC's travel poles are -lambda1 = -{lam:g} 1/s and "
            f"-K1/phi1 (-{32 / smc.phi1:.0f} to -{64 / smc.phi1:.0f} 1/s for K1 = 32-64): the "
            f"slow pole sets the settling, ln(50) / lambda1 = {math.log(50) / lam * 1e3:.0f} ms "
            "for every K1, and the x vibration is the yaw loop's delay limit cycle, which K1 "
            "does not touch: the four gains differ at noise level."),
        "smc_rotation_vibration": (
            f"The SMC's H A x term cancels {-design.control_yaw_stiffness:.0f} of the bearings' "
            f"{design.bearing_yaw_stiffness:.0f} N m/rad of yaw stiffness (net "
            f"{design.net_yaw_stiffness:.0f}); with the solid bench's computation delay of "
            f"{settings.computation_delay_s * 1e3:g} ms at a {settings.period_s * 1e3:g} ms "
            "period the lightly damped yaw mode becomes a limit cycle. The paper states "
            "neither its sampling period nor a delay."),
        "pdf_reduced_settling": (
            f"PK1V = {REDUCED_PK1V:g}, PK2V = {REDUCED_PK2V:g} per motor on {m:.4g} kg is a "
            f"critically damped double pole at -{omega:.1f} 1/s, whose linear 2 % settling "
            f"time, {CRITICAL_SETTLING_FACTOR} / {omega:.1f} = "
            f"{CRITICAL_SETTLING_FACTOR / omega:.3f} s, already rounds to 0.3 s; Coulomb "
            f"friction adds a dead band of breakaway W mu_s / (2 PK1V) = {dead_band * 1e6:.0f} "
            "µm (the paper-literal loop has no integral action). The same bench with the pole "
            f"at -{CRITICAL_SETTLING_FACTOR / FAST_POLE_SETTLING_S:.1f} 1/s (PK1V = "
            f"{fast['pk1v']:.0f}, PK2V = {fast['pk2v']:.1f}) settles in about 0.2 s: the "
            "paper's figure fits a lighter platform or other gains, which it does not give."),
        "cyclic_pdf_reduced_best": (
            "The I-P loop's proportional term acts on the measured velocity, so on a move at "
            f"speed v it lags by |PK2V| v / PK1V: {lag * 1e3:.1f} mm at the cycloid's peak "
            f"speed of {peak_speed:g} m/s, for both PDF gain sets (same ratio); the SMC "
            "carries the reference's velocity (S = H (x - x_ref)) and does not lag."),
        "cyclic_smc_chatters": (
            "On the solid bench the paper-literal PDF (13800 / -1290) measuring its scales is "
            "in its own limit cycle (the Fig. 15 vibration), bounded by the drives' force "
            "limit: its force command swings more at high frequency than the SMC's "
            "boundary-layer chatter; on the true state it is smooth."),
        "cyclic_smc_chatters_practice": (
            "The feed-forwards do not change the paper-gain PDF's limit cycle on its scales "
            "(cyclic_smc_chatters); on the true state it is smooth."),
        "cyclic_pdf_reduced_best_practice": (
            "With the feed-forwards the PDF carries the move itself; what is left is Coulomb "
            f"friction, a force none of them carries: a dead band of up to {dead_band * 1e6:.0f}"
            f" µm after each reversal, which the {settings.practice_position_gain_per_s:g} 1/s "
            "position loop removes only slowly, while the SMC's switching term rejects it."),
    }
