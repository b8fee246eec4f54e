"""The design workflow's commands: each step reads and writes files, the chain runs them all.

Examples::

    identify-plant results/bags/identification --output design/params.yaml --figures design
    design-smc design/params.yaml --poles -11 -100 --k 40 40 --phi 0.112 0.1 \\
        --output design/smc.yaml
    reduce-to-pdf design/smc.yaml --plant my_plant.yaml --output design/pdf.yaml
    frequency-response design/pdf.yaml --loop both --output design/sweeps
    servo-design-chain --output design

Exit codes: 0 done; 1 a run failed (a graph run, or the plant faulted in-process: the reason is
printed); 2 invalid input, or data the checks refuse.
"""
import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from experiment_runner.bag.reader import RunRecord, bag_files, load_run
from experiment_runner.design import figures
from experiment_runner.design.excitation import (
    DEFAULT_EXCITATION,
    check_excitation,
    check_excitation_run,
    excitation_experiment,
    stabilising_hold,
)
from experiment_runner.design.files import (
    design_model_of,
    read_experiment_file,
    write_experiment_file,
)
from experiment_runner.design.frequency_response import (
    LOOPS,
    closed_loop_response,
    sweep_experiment,
)
from experiment_runner.design.identify import (
    PlantIdentification,
    geometry_only,
    identify_plant,
    model_frequency_response,
    plant_frequency_responses,
    resonance_frequencies_hz,
    run_data,
    true_parameters,
)
from experiment_runner.design.reduction import (
    CRITICAL_SEARCH_MAX_FACTOR,
    TABLE_HEADER,
    LoopAssessment,
    PdfReduction,
    assess,
    closed_form_gains,
    critical_damping_factor,
    first_stable_factor,
    lowering_table,
    reduce_smc_to_pdf,
    rigid_critical_factor,
    scaled_gains,
    unlowered_pdf,
    with_period,
)
from experiment_runner.design.synthesis import synthesise_smc
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.inprocess import AlarmStop, first_alarm, run_in_process
from experiment_runner.processes import GraphError
from platform_sim.config import LoopConfig, PlantConfig
from platform_sim.machine import PlantFault
from platform_sim.model.parameters import PlatformParameters
from servo_controller.laws.pdf import PdfParameters
from servo_controller.laws.smc import SmcParameters

PAPER_PK1V, PAPER_PK2V = 13800.0, -1290.0
PAPER_LOWERED_PK1V, PAPER_LOWERED_PK2V = 1600.0, -149.56
PAPER_FACTOR = PAPER_PK1V / PAPER_LOWERED_PK1V
MODEL_GRID_POINTS = 6000
"""Frequencies (log-spaced to Nyquist) on which a model's resonances are read."""
DEFAULT_FACTORS = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, PAPER_FACTOR, 10.0, 12.0, 16.0)


# -- the steps ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class IdentificationResult:
    identification: PlantIdentification
    resonances_hz: dict[str, np.ndarray]
    truth: dict[str, float]  # the configured (simulated) plant's own values
    model_resonances_hz: dict[str, np.ndarray]


def identify_run(record: RunRecord, output: Path, figures_dir: Path | None = None,
                 bands_hz: tuple[float, float] | None = None,
                 geometry: PlatformParameters | None = None) -> IdentificationResult:
    """Identify a recorded excitation run; write the parameter file (and figures).

    The run's configuration gives the drive, the excitation and (unless ``geometry``) the
    geometry; its plant's own values are printed beside the estimates, as the truth of a
    simulated run (identification never reads them). ValueError for a run whose hold diverged
    or saturated (``check_excitation_run``).
    """
    experiment = Experiment.from_dict(record.configuration["experiment"])
    plant = experiment.plant
    geometry = geometry or geometry_only(plant.platform)
    data = run_data(record)
    problems = check_excitation_run(experiment, data)
    if problems:
        raise ValueError("the excitation run's data are refused: " + "; ".join(problems))
    identification = identify_plant(data, geometry, bands_hz)
    responses = plant_frequency_responses(data, geometry)
    resonances = {channel: resonance_frequencies_hz(r.frequency_hz, r.magnitude, channel)
                  for channel, r in responses.items()}
    identified_plant = PlantConfig(fidelity="analytical", platform=identification.design_model(),
                                   drive=plant.drive, loop=LoopConfig(period_s=data.period_s))
    truth = true_parameters(plant.platform, plant.fidelity)
    dense = np.geomspace(1.0, 0.5 / data.period_s, MODEL_GRID_POINTS)
    model_resonances = {channel: resonance_frequencies_hz(
        dense, np.abs(model_frequency_response(plant, dense, channel)), channel)
        for channel in responses}
    models = {label: {channel: model_frequency_response(config, r.frequency_hz, channel)
                      for channel, r in responses.items()}
              for label, config in (("identified analytical model", identified_plant),
                                    (f"simulated plant ({plant.fidelity})", plant))}
    report = identification.report(truth)
    report += "\n" + "\n".join(
        f"  {channel} resonances: {_hz(resonances[channel])}"
        + f" (simulated plant's model: {_hz(model_resonances[channel])})"
        for channel in responses)
    print(report)
    parameters = SmcParameters(design_model=identification.design_model())
    write_experiment_file(output, "identified_plant", "smc", parameters,
                          f"identify-plant: the identified analytical model as design_model\n"
                          f"{report}")
    sidecar = output.with_suffix(".identification.json")
    sidecar.write_text(json.dumps({**identification.to_dict(),
                                   "resonances_hz": {c: r.tolist()
                                                     for c, r in resonances.items()},
                                   "truth": truth}, indent=2))
    if figures_dir is not None:
        figures_dir.mkdir(parents=True, exist_ok=True)
        figures.plant_response_figure(figures_dir / "plant_frequency_response.png", responses,
                                      models, resonances)
    return IdentificationResult(identification, resonances, truth, model_resonances)


def _hz(values: np.ndarray) -> str:
    return ", ".join(f"{v:.1f} Hz" for v in values) or "none"


def synthesise(params_file: Path, poles, gains, boundary_layer, output: Path,
               switching: str = "saturation") -> SmcParameters:
    """design-smc: the SMC on a parameter file's design model; write the SMC file."""
    synthesis = synthesise_smc(design_model_of(params_file), tuple(poles), tuple(gains),
                               tuple(boundary_layer), switching=switching)
    report = synthesis.report()
    print(report)
    if not synthesis.design.is_stable:
        raise ValueError("the design fails its checks: " + "; ".join(synthesis.design.problems()))
    write_experiment_file(output, "smc_design", "smc", synthesis.parameters,
                          f"design-smc on {params_file}\n{report}", changed_only=False)
    return synthesis.parameters


@dataclasses.dataclass(frozen=True)
class ReductionResult:
    reduction: PdfReduction
    closed_form: tuple[np.ndarray, np.ndarray]
    table: list[LoopAssessment]
    rigid_factor: float
    sampled_factor: float
    chosen: LoopAssessment
    pdf: PdfParameters


def reduce_and_lower(smc_file: Path, plant: PlantConfig, output: Path,
                     factors=DEFAULT_FACTORS, factor: float | None = None,
                     delay_periods: float = 1.0,
                     figures_dir: Path | None = None) -> ReductionResult:
    """reduce-to-pdf: the SMC's PDF gains, then the gain-lowering study on ``plant``."""
    smc = read_experiment_file(smc_file).controller_config()
    if not isinstance(smc, SmcParameters):
        raise ValueError(f"{smc_file}: not an SMC parameter file")
    reduction = reduce_smc_to_pdf(smc)
    closed_form = closed_form_gains(smc)
    period = plant.loop.period_s
    delay = delay_periods * period
    high = unlowered_pdf(smc, period)
    rigid = rigid_critical_factor(high, plant.platform)
    sampled = critical_damping_factor(high, plant, delay)
    if factor is None:
        chosen_factor, choice = _default_factor(high, plant, sampled, delay)
    else:
        chosen_factor, choice = factor, "given"
    table = lowering_table(high, plant, sorted({*factors, rigid, sampled, chosen_factor}), delay)
    chosen = next(row for row in table if row.factor == chosen_factor)
    if not chosen.stable:  # a given factor: refused, nothing written
        stable = first_stable_factor(high, plant, sampled, delay)
        raise ValueError(
            f"--factor {factor:g} makes the lowered loop unstable on this plant:"
            f" {chosen.growth()}; " + (f"the smallest stable factor above critical damping"
                                       f" ({sampled:.4g}) is {stable:.4g}" if stable else
                                       f"no factor from {sampled:.4g} to"
                                       f" {CRITICAL_SEARCH_MAX_FACTOR:g} is stable"))
    lines = [reduction.report(),
             "  closed form (m K1 lambda1/phi1 and m lambda1 - b + m K1/phi1, split d2:d1):"
             f" PK1V {_pair(closed_form[0])}, PK2V {_pair(closed_form[1])}",
             f"  paper: PK1V = {PAPER_PK1V:g}, PK2V = {PAPER_PK2V:g}; the mean is off by"
             f" {_percent(reduction.pk1v_mean, PAPER_PK1V)},"
             f" {_percent(reduction.pk2v_mean, PAPER_PK2V)}",
             "",
             f"Gain lowering on the {plant.fidelity} plant, sampled at {period * 1e3:g} ms,"
             f" scale differencing, {delay * 1e3:g} ms computation delay (friction off;"
             f" lateral block damping {plant.platform.lateral_damping_n_s_m:g} N s/m)",
             TABLE_HEADER, *(row.row() for row in table),
             f"  critical damping of the travel pair: rigid continuous loop at factor"
             f" {rigid:.4g} (zeta^2 of the high gains), sampled realistic loop at"
             f" {sampled:.4g}; the paper's factor {PAPER_FACTOR:.4g}",
             f"  chosen factor {chosen.factor:.4g} ({choice}): PK1V = {chosen.pk1v:.6g},"
             f" PK2V = {chosen.pk2v:.6g} (paper {PAPER_LOWERED_PK1V:g} / {PAPER_LOWERED_PK2V:g});"
             " stable"]
    report = "\n".join(lines)
    print(report)
    pdf = scaled_gains(high, chosen.factor)
    write_experiment_file(output, "pdf_design", "pdf", pdf, f"reduce-to-pdf on {smc_file}\n"
                          f"{report}")
    if figures_dir is not None:
        figures_dir.mkdir(parents=True, exist_ok=True)
        figures.lowering_figure(figures_dir / "gain_lowering.png", table, chosen.factor)
    return ReductionResult(reduction, closed_form, table, rigid, sampled, chosen, pdf)


def _default_factor(high: PdfParameters, plant: PlantConfig, critical: float,
                    delay_s: float) -> tuple[float, str]:
    """The sampled loop's critical-damping factor; ValueError if the loop is unstable there,
    naming what grows and the smallest factor (if any) above it at which it is stable: gains
    that much lower are a choice for the engineer (``--factor``), not a default."""
    at_critical = assess(high, plant, critical, delay_s)
    if at_critical.stable:
        return critical, "critical damping of the travel pair"
    stable = first_stable_factor(high, plant, critical, delay_s)
    if stable is None:
        tail = (f"no factor up to {CRITICAL_SEARCH_MAX_FACTOR:g} is stable: lower gains do not"
                " damp it")
        if plant.fidelity == "analytical":
            tail += (" (the analytical model's yaw mode has no damping; reduce-to-pdf without"
                     " --plant lowers the gains on the high-fidelity plant)")
    else:
        soft = assess(high, plant, stable, delay_s)
        gm = 20.0 * np.log10(soft.gain_margin) if 0.0 < soft.gain_margin < np.inf else np.inf
        tail = (f"the smallest stable factor above it is {stable:.4g} (travel pair damping"
                f" {soft.travel_damping:.3f}, gain margin {gm:.1f} dB); --factor writes such"
                " gains")
    raise ValueError(f"the loop is unstable at the critical-damping factor {critical:.4g}:"
                     f" {at_critical.growth()}; {tail}")


def _pair(values) -> str:
    return " / ".join(f"{v:.6g}" for v in values)


def _percent(value: float, reference: float) -> str:
    return f"{100.0 * (value - reference) / reference:+.2f} %"


def run(experiment: Experiment, output: Path, in_process: bool) -> RunRecord:
    """The experiment through the graph (recorded to ``output/bags/<name>``) or in-process."""
    if in_process:
        record = run_in_process(experiment)
        alarm = first_alarm(record)
        if alarm is not None:  # the graph's runner fails the run there: so does this one
            raise AlarmStop(f"{experiment.name}: {alarm}")
        return record
    result = run_experiment(experiment, output / "bags" / experiment.name,
                            output / "logs" / experiment.name, RunOptions(show_progress=True))
    return load_run(result.bag)


class ChainStopped(Exception):
    """The chain stopped at ``step``; the files of the steps before it are kept in ``output``
    and their results carried here."""

    def __init__(self, step: str, reason: str, output: Path,
                 identification: IdentificationResult, smc: SmcParameters) -> None:
        super().__init__(f"stopped at {step}: {reason} (what the steps before it made is in"
                         f" {output})")
        self.identification, self.smc = identification, smc


@dataclasses.dataclass(frozen=True)
class ChainResult:
    identification: IdentificationResult
    smc: SmcParameters
    reduction: ReductionResult


def design_chain(output: Path, plant: PlantConfig, pdf_period_s: float,
                 in_process: bool = False, duration_s: float | None = None,
                 poles=(-11.0, -100.0), gains=(40.0, 40.0),
                 boundary_layer=(0.112, 0.1)) -> ChainResult:
    """Excite (through the graph), identify, synthesise, reduce, lower: the whole workflow.

    The excitation runs on ``plant`` with the hold ``stabilising_hold`` picks for it; the PDF
    is lowered on the same plant sampled at ``pdf_period_s`` (the drive's period, which need
    not be the excitation's).
    """
    excitation = (DEFAULT_EXCITATION if duration_s is None
                  else dataclasses.replace(DEFAULT_EXCITATION, duration_s=duration_s))
    excitation = dataclasses.replace(
        excitation, f1_hz=min(excitation.f1_hz, 0.3 / plant.loop.period_s))
    hold, choice = stabilising_hold(plant, excitation)
    print(choice)
    experiment = excitation_experiment("identification", plant, excitation, hold)
    problems = check_excitation(experiment)
    if problems:
        raise ValueError("the excitation experiment: " + "; ".join(problems))
    output.mkdir(parents=True, exist_ok=True)
    record = run(experiment, output, in_process)
    print("\n== identification")
    identification = identify_run(record, output / "params.yaml", output / "figures")
    print("\n== SMC synthesis")
    smc = synthesise(output / "params.yaml", poles, gains, boundary_layer,
                     output / "smc.yaml")
    print("\n== reduction to PDF and gain lowering")
    target = with_period(plant, pdf_period_s)
    try:
        reduction = reduce_and_lower(output / "smc.yaml", target, output / "pdf.yaml",
                                     figures_dir=output / "figures")
    except ValueError as exc:
        stopped = ChainStopped("the reduction to PDF", str(exc), output, identification, smc)
        (output / "summary.json").write_text(json.dumps(
            {"stopped": str(stopped), **identification_summary(identification)}, indent=2))
        raise stopped from None
    result = ChainResult(identification, smc, reduction)
    summary = chain_summary(result, plant)
    (output / "summary.json").write_text(json.dumps(summary, indent=2))
    print("\n== summary\n" + "\n".join(f"  {key}: {value}" for key, value in
                                        summary["headline"].items()))
    return result


def identification_summary(identification: IdentificationResult) -> dict:
    """The identified values against the simulated plant's, and the resonances."""
    truth = identification.truth
    return {
        "identification": {name: {"value": e.value, "sigma": e.sigma, "true": truth[name]}
                           for name, e in identification.identification.estimates.items()},
        "resonances_hz": {c: r.tolist() for c, r in identification.resonances_hz.items()},
        "model_resonances_hz": {c: r.tolist() for c, r in
                                identification.model_resonances_hz.items()},
    }


def chain_summary(result: ChainResult, plant: PlantConfig) -> dict:
    """The chain's numbers against the simulated plant's and the paper's (summary.json)."""
    estimates = result.identification.identification.estimates
    truth = result.identification.truth
    reduction = result.reduction
    true_gains = closed_form_gains(dataclasses.replace(result.smc,
                                                       design_model=plant.platform))
    chosen = reduction.chosen
    headline = {
        "mass_kg": f"{estimates['mass_kg'].text()} (true {truth['mass_kg']:.6g})",
        "k_e": f"{estimates['k_e'].text()} (true {truth['k_e']:.6g})",
        "PK1V mean": f"{reduction.reduction.pk1v_mean:.6g} (closed form from the true"
                     f" parameters {np.mean(true_gains[0]):.6g}, paper {PAPER_PK1V:g})",
        "PK2V mean": f"{reduction.reduction.pk2v_mean:.6g} (closed form"
                     f" {np.mean(true_gains[1]):.6g}, paper {PAPER_PK2V:g})",
        "critical-damping factor": f"rigid {reduction.rigid_factor:.4g}, sampled"
                                   f" {reduction.sampled_factor:.4g}, paper {PAPER_FACTOR:.4g}",
        "lowered gains": f"PK1V {chosen.pk1v:.6g}, PK2V {chosen.pk2v:.6g} (paper"
                         f" {PAPER_LOWERED_PK1V:g} / {PAPER_LOWERED_PK2V:g})",
    }
    return {
        "headline": headline,
        **identification_summary(result.identification),
        "reduction": {"pk1v": reduction.reduction.pk1v.tolist(),
                      "pk2v": reduction.reduction.pk2v.tolist(),
                      "pk1v_closed_form_true": true_gains[0].tolist(),
                      "pk2v_closed_form_true": true_gains[1].tolist(),
                      "paper": [PAPER_PK1V, PAPER_PK2V]},
        "lowering": [{"factor": row.factor, "pk1v": row.pk1v, "pk2v": row.pk2v,
                      "spectral_radius": row.spectral_radius, "gain_margin": row.gain_margin,
                      "phase_margin_deg": row.phase_margin_deg, "crossover_hz": row.crossover_hz,
                      "travel_damping": row.travel_damping, "rigid_damping": row.rigid_damping,
                      "weakest_damping": row.weakest_damping,
                      "weakest_frequency_hz": row.weakest_frequency_hz}
                     for row in reduction.table],
        "critical_factor": {"rigid": reduction.rigid_factor, "sampled": reduction.sampled_factor,
                            "paper": PAPER_FACTOR},
        "chosen_factor": chosen.factor,
    }


# -- the commands ------------------------------------------------------------------------------

def _command(parse: Callable[[list[str]], argparse.Namespace],
             body: Callable[[argparse.Namespace], None], argv: list[str] | None) -> int:
    """Run a command's body with the workflow's exit codes (2 invalid input, 1 a failed run)."""
    argv = sys.argv[1:] if argv is None else argv
    if "--ros-args" in argv:
        argv = argv[:argv.index("--ros-args")]
    args = parse(argv)
    try:
        body(args)
    except GraphError as exc:
        print(f"{exc}", file=sys.stderr)
        return 1
    except PlantFault as exc:
        print(f"the plant faulted in the in-process run: {exc}", file=sys.stderr)
        return 1
    except AlarmStop as exc:
        print(f"the drives stopped in the in-process run: {exc}", file=sys.stderr)
        return 1
    except ChainStopped as exc:
        print(f"{exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError, KeyError) as exc:
        print(f"invalid input: {exc}", file=sys.stderr)
        return 2
    return 0


def _parser(prog: str, description: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=prog, description=description,
                                   formatter_class=argparse.ArgumentDefaultsHelpFormatter)


def load_bag(path: Path) -> RunRecord:
    """``load_run`` of a bag folder; ValueError naming the path if it holds no bag."""
    if not (Path(path).is_dir() and bag_files(path)):
        raise ValueError(f"{path}: not a bag folder (no .mcap files)")
    record = load_run(path)
    if "experiment" not in record.configuration:
        raise ValueError(f"{path}: the bag carries no experiment configuration")
    return record


def plant_of(path: Path | None) -> PlantConfig:
    """The plant configuration of an experiment file or of a bag's configuration."""
    if path is None:
        return PlantConfig()
    path = Path(path)
    if path.is_dir():
        return Experiment.from_dict(load_bag(path).configuration["experiment"]).plant
    return read_experiment_file(path).plant


def identify_main(argv: list[str] | None = None) -> int:
    p = _parser("identify-plant", "Identify the analytical model from an excitation bag.")
    p.add_argument("bag", type=Path, help="bag of an excitation run (servo-design-chain, or"
                   " experiment-runner with controller_parameters.excitation.*)")
    p.add_argument("--output", type=Path, required=True, help="parameter file to write")
    p.add_argument("--figures", type=Path, help="folder for the frequency-response figure")
    p.add_argument("--bands", type=float, nargs=2, metavar=("TRAVEL_HZ", "YAW_HZ"),
                   help="band edges of the travel and yaw fits (default: from the excitation)")
    p.add_argument("--geometry", type=Path, help="experiment file whose plant.platform gives"
                   " d1, d2 and the block layout (default: the bag's configuration)")

    def body(args: argparse.Namespace) -> None:
        geometry = (geometry_only(plant_of(args.geometry).platform) if args.geometry
                    else None)
        identify_run(load_bag(args.bag), args.output, args.figures,
                     tuple(args.bands) if args.bands else None, geometry)
    return _command(p.parse_args, body, argv)


def design_smc_main(argv: list[str] | None = None) -> int:
    p = _parser("design-smc", "Synthesise the SMC on an identified model, with its checks.")
    p.add_argument("params", type=Path, help="parameter file (identify-plant's output)")
    p.add_argument("--poles", type=float, nargs=2, default=(-11.0, -100.0),
                   help="sliding poles of travel and yaw (rad/s)")
    p.add_argument("--k", type=float, nargs=2, default=(40.0, 40.0),
                   help="reaching gains K1, K2")
    p.add_argument("--phi", type=float, nargs=2, default=(0.112, 0.1),
                   help="boundary layer widths phi1 (m/s), phi2 (rad/s)")
    p.add_argument("--switching", default="saturation", choices=("saturation", "sign"))
    p.add_argument("--output", type=Path, required=True, help="SMC parameter file to write")
    return _command(p.parse_args, lambda a: synthesise(a.params, a.poles, a.k, a.phi,
                                                       a.output, a.switching), argv)


def reduce_main(argv: list[str] | None = None) -> int:
    p = _parser("reduce-to-pdf", "Reduce the SMC to the FANUC PDF form and lower its gains.")
    p.add_argument("smc", type=Path, help="SMC parameter file (design-smc's output)")
    p.add_argument("--plant", type=Path, help="experiment file or bag whose plant (fidelity,"
                   " period, drive) the gains are lowered on (default: the high-fidelity"
                   " plant at 1 ms)")
    p.add_argument("--period", type=float, help="the drive's period (s), overriding the"
                   " plant's")
    p.add_argument("--delay-periods", type=float, default=1.0,
                   help="computation delay in periods (0..2; 1: one sample, as in the notes)")
    p.add_argument("--factors", type=float, nargs="+", default=DEFAULT_FACTORS,
                   help="gain reduction factors of the table")
    p.add_argument("--factor", type=float, help="the factor to write (default: the sampled"
                   " loop's critical-damping factor)")
    p.add_argument("--output", type=Path, required=True, help="PDF parameter file to write")
    p.add_argument("--figures", type=Path, help="folder for the gain-lowering figure")

    def body(args: argparse.Namespace) -> None:
        plant = plant_of(args.plant)
        if args.period:
            plant = with_period(plant, args.period)
        reduce_and_lower(args.smc, plant, args.output, args.factors, args.factor,
                         args.delay_periods, args.figures)
    return _command(p.parse_args, body, argv)


def chain_main(argv: list[str] | None = None) -> int:
    p = _parser("servo-design-chain", "Excite, identify, synthesise, reduce and lower: the"
                " paper's workflow in one command.")
    p.add_argument("--output", type=Path, required=True, help="folder for bags and files")
    p.add_argument("--plant", type=Path, help="experiment file or bag whose plant (platform,"
                   " drive, fidelity, period) to excite (default: ours)")
    p.add_argument("--fidelity", choices=("analytical", "high_fidelity"),
                   help="the plant model (default: the --plant file's, else high_fidelity)")
    p.add_argument("--period", type=float,
                   help="control period of the excitation run (s; default: the --plant"
                   " file's, else 1 ms)")
    p.add_argument("--pdf-period", type=float, default=1e-3,
                   help="the drive's period the PDF gains are lowered at (s)")
    p.add_argument("--duration", type=float, help="excitation length (s; default"
                   f" {DEFAULT_EXCITATION.duration_s:g}: half common, half differential)")
    p.add_argument("--in-process", action="store_true",
                   help="run the excitation without ROS (no bag; for quick studies)")

    def body(args: argparse.Namespace) -> None:
        plant = plant_of(args.plant)
        if args.fidelity:
            plant = dataclasses.replace(plant, fidelity=args.fidelity)
        if args.period:
            plant = with_period(plant, args.period)
        design_chain(args.output, plant, args.pdf_period, args.in_process, args.duration)
    return _command(p.parse_args, body, argv)


def frequency_response_main(argv: list[str] | None = None) -> int:
    p = _parser("frequency-response", "Closed-loop frequency response by sine sweep"
                " (velocity and position loop), as SERVO GUIDE measures it.")
    p.add_argument("controller", type=Path, nargs="?",
                   help="PDF parameter file (e.g. reduce-to-pdf's output) to sweep")
    p.add_argument("--bag", type=Path, nargs="+", help="analyse recorded sweep bags instead")
    p.add_argument("--loop", default="both", choices=(*LOOPS, "both"))
    p.add_argument("--f0", type=float, default=0.5, help="sweep start (Hz)")
    p.add_argument("--f1", type=float, default=200.0, help="sweep end (Hz)")
    p.add_argument("--velocity-amplitude", type=float, default=0.02, help="m/s")
    p.add_argument("--position-amplitude", type=float, default=1e-3, help="m")
    p.add_argument("--duration", type=float, default=8.0, help="sweep time (s)")
    p.add_argument("--plant", type=Path, help="experiment file or bag whose plant to run on"
                   " (default: the controller file's)")
    p.add_argument("--in-process", action="store_true", help="run without ROS (no bag)")
    p.add_argument("--output", type=Path, required=True, help="folder for bags and figure")

    def body(args: argparse.Namespace) -> None:
        if args.bag:
            responses = [closed_loop_response(load_bag(bag)) for bag in args.bag]
        elif args.controller:
            base = read_experiment_file(args.controller)
            if args.plant:
                base = base.with_changes(plant=plant_of(args.plant))
            amplitudes = {"velocity": args.velocity_amplitude,
                          "position": args.position_amplitude}
            loops = LOOPS if args.loop == "both" else (args.loop,)
            responses = []
            for loop in loops:
                sweep = sweep_experiment(base, loop, args.f0, args.f1, amplitudes[loop],
                                         args.duration)
                responses.append(closed_loop_response(run(sweep, args.output,
                                                          args.in_process), sweep))
        else:
            raise ValueError("give a controller file to sweep or --bag to analyse")
        for response in responses:
            print(response.summary())
        args.output.mkdir(parents=True, exist_ok=True)
        print(figures.closed_loop_figure(args.output / "closed_loop_response.png", responses))
    return _command(p.parse_args, body, argv)


COMMANDS = {"identify-plant": identify_main, "design-smc": design_smc_main,
            "reduce-to-pdf": reduce_main, "servo-design-chain": chain_main,
            "frequency-response": frequency_response_main}

if __name__ == "__main__":  # the ros2-run wrappers: python -m experiment_runner.design.cli <cmd>
    raise SystemExit(COMMANDS[sys.argv[1]](sys.argv[2:]))
