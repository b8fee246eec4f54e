"""``analyse-bag`` (the metrics of one bag) and ``build-report`` (figures and report from bags).

Examples::

    analyse-bag results/bags/smc_k40_high_fidelity
    analyse-bag results/bags/cyclic_smc --json --figure /tmp/cyclic.png
    analyse-bag my_recording --settle-band-um 5 --vibration-window 0.6 1.0
    analyse-bag long_recording --stream        # tracking, sync and force in bounded memory
    analyse-bag damaged_recording --salvage    # the intact part, and what is missing
    build-report --results results             # re-analyse results/bags, rewrite the report

Both read any rosbag2 MCAP bag of the graph's topics: recorded by ``run-paper-experiments``
or ``experiment-runner``, or by ``ros2 bag record`` (compressed or not, split or not).
A damaged bag (a chunk that fails its checks, a file not closed by its writer) is refused
with one line naming the damage, unless ``--salvage`` is given.
"""
import argparse
import contextlib
import dataclasses
import json
import sys
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from experiment_runner import paper
from experiment_runner.analysis import claims as paper_claims
from experiment_runner.analysis import figures, robustness
from experiment_runner.analysis.metrics import (
    DEFAULT_VIBRATION_BAND_HZ,
    RunArrays,
    analyse_stream,
    settling_time,
    summarise_run,
)
from experiment_runner.analysis.report import KEY_METRICS, ReportFigure, write_report
from experiment_runner.bag.gaps import StepReport, step_report, steps_in
from experiment_runner.bag.reader import (
    CONFIGURATION_TOPIC,
    BagDamageWarning,
    BagError,
    BagWarning,
    Damage,
    DamagedBagError,
    _RunAccumulator,  # the reader's message folding, reused for slices of a long bag
    bag_info,
    iter_messages,
    load_run,
    open_bag,
)
from platform_sim import contract
from platform_sim.contract import Y

# The paper's own figure for the SMC's sustained vibration (Sec. 6: "less than +-2e-6 m"):
# the absolute band a grinding engineer would settle into, beside the 2 % band.
DEFAULT_ABSOLUTE_BAND_M = 2e-6
RUNS_FILE = "runs.json"  # what run-paper-experiments ran: settings, status and wall time per run
STREAM_STEPS = 10000  # state samples per slice in --stream mode


# ---------------------------------------------------------------- one run


def _configured(record, *path: str) -> Any:
    """A value of the experiment configuration the bag carries (None if it has none)."""
    value: Any = record.configuration.get("experiment")
    for key in path:
        if not isinstance(value, Mapping):
            return None
        value = value.get(key)
    return value


def _motor_span_m(record) -> float | None:
    """d1 + d2 from the bag's configuration: the scales' commanded difference needs it."""
    plant = _configured(record, "plant") or {}
    if "platform.d1_m" in plant and "platform.d2_m" in plant:
        return float(plant["platform.d1_m"]) + float(plant["platform.d2_m"])
    return None


def summarise(record, baselines: Mapping[str, Any] | None = None, *,
              settle_band_abs_m: float = DEFAULT_ABSOLUTE_BAND_M,
              vibration_window_s=None, vibration_band_hz=DEFAULT_VIBRATION_BAND_HZ) -> dict:
    """``summarise_run`` with the 2 % band, plus the settling time into an absolute band.

    A cyclic move ends where it started, so it has no step response: its ``travel`` entry
    (which ``summarise_run`` would scale by a step of floating-point noise) is None.
    """
    summary = summarise_run(record, baselines=baselines, motor_span_m=_motor_span_m(record),
                            vibration_window_s=vibration_window_s,
                            vibration_band_hz=vibration_band_hz)
    if _configured(record, "trajectory", "profile") == "cyclic":
        summary["travel"] = None
    travel = summary["travel"]
    absolute = None
    if travel is not None:
        run = RunArrays.from_record(record)
        settling = settling_time(run.t_s, run.position[:, Y], travel["target_m"],
                                 band_abs=settle_band_abs_m, start_s=travel["start_s"])
        absolute = {"band_m": settle_band_abs_m, "settled": bool(np.isfinite(settling)),
                    "settling_time_s": float(settling) if np.isfinite(settling) else None}
    summary["settling_absolute_band"] = absolute
    return summary


def describe_absolute_settling(summary: Mapping) -> str | None:
    entry = summary.get("settling_absolute_band")
    if entry is None:
        return None
    band = paper_claims.format_quantity(entry["band_m"], "m")
    if not entry["settled"]:
        return f"not settled into ±{band} in the record"
    return f"{paper_claims.format_quantity(entry['settling_time_s'], 's')} into ±{band}"


def _key_metric_lines(summary: Mapping) -> list[str]:
    lines = []
    for label, path, unit in KEY_METRICS:
        value: Any = summary
        for key in path:
            value = value.get(key) if isinstance(value, Mapping) else None
        if value is not None:
            text = (f"{100 * value:.3g} %" if unit == "%"
                    else paper_claims.format_quantity(value, unit))
            lines.append(f"  {label}: {text}")
    absolute = describe_absolute_settling(summary)
    if absolute:
        lines.append(f"  settling, absolute band: {absolute}")
    start, end = summary["vibration_window_s"]
    band = summary["settings"]["vibration_band_hz"]
    lines.append(f"  vibration window: {start:.3f}-{end:.3f} s "
                 f"({summary['vibration_window_basis']}), band {band} Hz")
    return lines


# ---------------------------------------------------------------- streaming


def iter_record_chunks(folder: Path, steps_per_chunk: int = STREAM_STEPS, *,
                       salvage: bool = False, damage: list[Damage] | None = None
                       ) -> Iterator[Any]:
    """Consecutive slices of a run (state and command arrays), read in bounded memory.

    Each slice has the RunRecord attributes that ``metrics.analyse_stream`` reads; it holds
    about ``steps_per_chunk`` state samples and the commands that arrived with them.
    ``salvage`` and ``damage`` as for iter_messages.
    """
    topics = (contract.STATE_TOPIC, contract.COMMAND_TOPIC)

    def fresh():
        return _RunAccumulator()

    def sliced(run):
        return SimpleNamespace(state_time_ns=run.state_time.take(),
                               position=run.position.take(),
                               command_time_ns=run.command_time.take(),
                               command_force_n=run.command_force.take())

    run, states = fresh(), 0
    for topic, log_time_ns, message in iter_messages(folder, topics, salvage=salvage,
                                                     damage=damage):
        run.handlers[topic](message, log_time_ns)
        states += topic == contract.STATE_TOPIC
        if states == steps_per_chunk:
            yield sliced(run)
            run, states = fresh(), 0
    if states:
        yield sliced(run)


def stream_summary(folder: Path, steps_per_chunk: int = STREAM_STEPS, *,
                   salvage: bool = False, damage: list[Damage] | None = None) -> dict:
    """Tracking, scale sync and force statistics of a bag of any length (analyse_stream).
    A damage met by both passes (latched topics, then the rest) is listed once."""
    bag = open_bag(folder)
    latched = _RunAccumulator()  # the (small) reference and configuration
    found: list[Damage] = []
    for topic, log_time_ns, message in iter_messages(
            bag, [contract.TRAJECTORY_TOPIC, CONFIGURATION_TOPIC], salvage=salvage,
            damage=found):
        latched.handlers[topic](message, log_time_ns)
    span = _motor_span_m(SimpleNamespace(configuration=latched.configuration or {}))
    summary = analyse_stream(iter_record_chunks(bag, steps_per_chunk, salvage=salvage,
                                                damage=found),
                             latched.reference(), motor_span_m=span)
    if damage is not None:
        damage.extend({(d.path, d.kind, d.offset): d for d in found}.values())
    return summary


# ---------------------------------------------------------------- the paper's report


def foreign_messages(bag: Path) -> str:
    """Why a bag of this project holds more than its own run ("" if it does not): each run
    publishes its reference and configuration once, so more means another graph's latched
    messages reached this one."""
    topics = bag_info(bag)["topics"]
    counts = {topic: topics.get(topic, {}).get("message_count", 0)
              for topic in (CONFIGURATION_TOPIC, contract.TRAJECTORY_TOPIC)}
    if all(count <= 1 for count in counts.values()):
        return ""
    return ("the bag holds " + ", ".join(f"{count} {topic} messages"
                                         for topic, count in counts.items())
            + ": another graph's latched messages reached this run")


@dataclass(frozen=True)
class ReportOutcome:
    report: Path
    metrics: Path
    verdicts: list
    failed: dict[str, str]  # experiment -> reason


def _run_info(recipe: paper.Recipe | None, status: Mapping, bag: Path, summary) -> dict:
    info: dict[str, Any] = {"bag": bag}
    if recipe is not None:
        experiment = recipe.experiment
        plant = experiment.plant
        info["reproduces"] = recipe.purpose
        info["controller"] = (f"{experiment.controller} "
                              f"{json.dumps(experiment.controller_parameters, sort_keys=True)}")
        info["plant"] = (f"{plant.fidelity}, payload {plant.platform.payload_mass_kg:g} kg, "
                         f"computation delay {plant.drive.computation_delay_s * 1e3:g} ms, "
                         f"period {plant.loop.period_s * 1e3:g} ms")
        info["trajectory"] = paper.describe_trajectory(experiment.trajectory)
    for key, label in (("status", "status"), ("steps", "steps"), ("wall_s", "wall time (s)")):
        if key in status:
            info[label] = status[key]
    absolute = describe_absolute_settling(summary) if summary else None
    if absolute:
        info["settling, absolute band"] = absolute
    return info


def _draw_figures(figure_dir: Path, recipes: Mapping[str, paper.Recipe], records: Mapping
                  ) -> list[ReportFigure]:
    drawn = []
    for spec in paper.paper_figures():
        present = [name for name in spec.experiments if name in records]
        if not present:
            continue
        runs = [(recipes[name].label if name in recipes else name, records[name])
                for name in present]
        missing = [name for name in spec.experiments if name not in records]
        caption = spec.caption + (f" (not run: {', '.join(missing)})" if missing else "")
        path = spec.plot(runs, figure_dir / spec.file_name, **spec.options)
        drawn.append(ReportFigure(path, caption, tuple(present)))
    return drawn


def _setup_section(settings: paper.PaperSettings, statuses: Mapping[str, Mapping],
                   budget: float) -> list[str]:
    completed = [s for s in statuses.values() if s.get("status") == "completed"]
    lines = ["## How the experiments were run", "",
             paper.__doc__.split("\n\n", 1)[1].strip(), "",
             f"Budget factor {budget:g}. Settings (SI units):", ""]
    lines += [f"- {name}: {value}" for name, value in dataclasses.asdict(settings).items()]
    if completed:
        lines += ["", f"{len(completed)} graph runs, {sum(s['steps'] for s in completed)} "
                      f"steps, {sum(s['wall_s'] for s in completed):.0f} s of wall time."]
    return lines + [""]


def build_report(results_dir: Path) -> ReportOutcome:
    """Analyse every bag in results_dir/bags, draw the figures, write report.md and
    metrics.json. Uses results_dir/runs.json (written by run-paper-experiments) for the
    settings and the status of each run; bags without a recipe are reported under their name."""
    results_dir = Path(results_dir)
    runs_file = results_dir / RUNS_FILE
    ran = json.loads(runs_file.read_text()) if runs_file.is_file() else {}
    settings = paper.PaperSettings(**{key: value for key, value in
                                      ran.get("settings", {}).items()})
    statuses: dict[str, dict] = ran.get("runs", {})
    recipes = {recipe.name: recipe for recipe in paper.paper_recipes(settings)}
    bags = results_dir / "bags"
    names = [name for name in statuses if (bags / name).is_dir()] + sorted(
        path.name for path in bags.glob("*") if path.is_dir() and path.name not in statuses)
    failed = {name: status["status"] for name, status in statuses.items()
              if status.get("status") != "completed"}
    records = {}
    for name in names:
        if name in failed:
            continue
        try:  # a damaged bag (a torn one too) is named in the report, not analysed
            record = load_run(bags / name)
            problem = (str(DamagedBagError(record.damage[0])) if record.damage
                       else foreign_messages(bags / name))
        except BagError as exc:
            problem = str(exc)
        if problem:
            failed[name] = statuses.setdefault(name, {})["status"] = f"REJECTED: {problem}"
        else:
            records[name] = record
    measured: dict[str, Any] = {}
    for name, record in records.items():
        wanted = recipes[name].baselines if name in recipes else ()
        measured[name] = summarise(record, {b: records[b] for b in wanted if b in records})
    chosen_smc = recipes["smc_k40_high_fidelity"].experiment.controller_config()
    measured["reduction"] = paper.smc_reduction(chosen_smc)
    measured["reduction_at_paper_mass"] = paper.smc_reduction(paper.at_paper_mass(chosen_smc))
    figure_list = _draw_figures(results_dir / "figures", recipes, records)
    runs_info = {name: _run_info(recipes.get(name), statuses.get(name, {}), bags / name,
                                 measured.get(name)) for name in names}
    for name in statuses:  # a run that failed before its bag existed is still listed
        runs_info.setdefault(name, {"bag": None, "status": statuses[name].get("status")})
    claims = paper_claims.paper_claims(paper.CLAIM_EXPERIMENTS)
    report, metrics = write_report(results_dir, measured, claims, figure_list, runs_info,
                                   explanations=paper.claim_explanations(settings),
                                   counter_experiments=paper.counter_experiments(),
                                   predictions=paper.claim_predictions(settings))
    with report.open("a", encoding="utf-8") as stream:
        stream.write("\n" + "\n".join(_setup_section(settings, statuses,
                                                     ran.get("budget", 1.0))))
        stream.write("\n".join(robustness.report_section(results_dir)))
    return ReportOutcome(report, metrics, paper_claims.evaluate_claims(claims, measured),
                         failed)


def claims_summary(verdicts) -> str:
    """The claims table in short, for the terminal."""
    words = {True: "holds", False: "DOES NOT HOLD", None: "undecided"}
    return "\n".join(f"  {claim.id}: {words[verdict.holds]} ({verdict.measured})"
                     for claim, verdict in verdicts)


# ---------------------------------------------------------------- command lines


def _analyse_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="analyse-bag", description="The metrics of one bag.",
                                epilog=__doc__.split("\n\n")[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, help="a rosbag2 folder (metadata.yaml and .mcap files)")
    p.add_argument("--json", action="store_true", help="print every metric as JSON")
    p.add_argument("--figure", type=Path, help="also draw the run's travel into this PNG")
    p.add_argument("--baseline", type=Path, action="append", default=[],
                   help="another bag: report the difference from it (repeatable)")
    p.add_argument("--settle-band-um", type=float, default=DEFAULT_ABSOLUTE_BAND_M * 1e6,
                   help="absolute settling band in µm, beside the 2 %% band (default %(default)g)")
    p.add_argument("--vibration-window", type=float, nargs=2, metavar=("T0", "T1"),
                   help="steady-state window in s (default: from settling to the end)")
    p.add_argument("--vibration-band", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="vibration band in Hz; 0 opens a side (default: above 20 Hz)")
    p.add_argument("--stream", action="store_true",
                   help="only tracking, sync and force statistics, in bounded memory")
    p.add_argument("--salvage", action="store_true",
                   help="analyse the intact part of a damaged bag and say what is missing "
                        "(default: refuse a damaged bag)")
    return p


@contextlib.contextmanager
def _bag_notes(notes: list[str]) -> Iterator[None]:
    """Collect the reader's warnings about a bag as one-line notes (damage is reported from
    the damage lists, not from its warnings); other warnings pass through."""
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BagWarning)
            yield
    finally:
        # Passed on once the recording has stopped: inside it, showwarning appends to the
        # list being walked (a numpy warning made this loop forever, filling the memory).
        for warning in caught:
            if issubclass(warning.category, BagDamageWarning):
                continue
            if issubclass(warning.category, BagWarning):
                notes.append(str(warning.message))
            else:
                warnings.showwarning(warning.message, warning.category,
                                     warning.filename, warning.lineno)


def _damage_fields(damage: list[Damage], notes: list[str]) -> dict:
    """The --json fields that say what the analysis could not read."""
    lost = [d.messages_lost for d in damage]
    return {"damage": [{"bag": str(d.path.parent), **d.as_dict()} for d in damage],
            "messages_lost": None if None in lost else sum(lost),
            "warnings": notes}


def _gap_fields(report: StepReport | None, summary: Mapping, origin_s: float = 0.0
                ) -> tuple[dict, list[str]]:
    """The --json fields on missing steps, and the stderr lines that say so: each gap, and
    which metrics were computed over missing states. ``origin_s``: the stamp of the first
    state, where the summary's times start."""
    if report is None:
        return {"gaps": [], "steps": None, "metrics_over_gaps": None}, []
    lines = [f"missing steps: {line}" for line in report.lines()]
    over = None
    if report.missing:
        window = summary.get("vibration_window_s")
        state_gaps = [g for g in report.gaps if g.topic == contract.STATE_TOPIC]
        in_window = steps_in(state_gaps, window[0] + origin_s,
                             window[1] + origin_s) if window else None
        over = {"record": report.missing, "vibration_window": in_window}
        lines.append(
            f"the metrics are computed over {summary.get('state_samples')} states with "
            f"{report.missing} missing (travel, tracking, sync and force span the whole "
            f"record" + (f"; the vibration window {window[0]:.3f}-{window[1]:.3f} s holds "
                         f"{in_window} of them)" if window else ")"))
    return {"gaps": [g.as_dict() for g in report.gaps], "steps": report.as_dict(),
            "metrics_over_gaps": over}, lines


def _analyse(args, damage: list[Damage]) -> tuple[dict, Any]:
    """The summary (and the record, None when streaming) of the bag the arguments name."""
    if args.stream:
        return stream_summary(args.bag, salvage=args.salvage, damage=damage), None

    def load(path: Path):
        record = load_run(path, salvage=args.salvage)
        damage.extend(record.damage)
        return record

    record = load(args.bag)
    if len(record.state_time_ns) < 2:
        raise BagError(f"{args.bag}: fewer than two {contract.STATE_TOPIC} messages")
    band = None if args.vibration_band is None else tuple(
        edge or None for edge in args.vibration_band)
    summary = summarise(record, {path.name: load(path) for path in args.baseline},
                        settle_band_abs_m=args.settle_band_um * 1e-6,
                        vibration_window_s=args.vibration_window,
                        vibration_band_hz=band if band is not None
                        else DEFAULT_VIBRATION_BAND_HZ)
    return summary, record


def analyse_main(argv: list[str] | None = None) -> int:
    args = _analyse_parser().parse_args(argv)
    notes: list[str] = []
    damage: list[Damage] = []
    try:
        with _bag_notes(notes):
            summary, record = _analyse(args, damage)
        if damage and not args.salvage:  # a torn tail is read past, but not analysed
            raise DamagedBagError(damage[0])
    except (OSError, ValueError, KeyError) as exc:
        for note in notes:
            print(f"analyse-bag: warning: {note}", file=sys.stderr)
        print(f"analyse-bag: {exc}", file=sys.stderr)
        if args.json:
            refused = list(damage)
            if isinstance(exc, DamagedBagError) and exc.damage not in refused:
                refused.append(exc.damage)
            print(json.dumps({"bag": str(args.bag), "refused": str(exc),
                              **_damage_fields(refused, notes)}, indent=2))
        return 1
    try:
        with warnings.catch_warnings():  # the damage is reported once, from the load above
            warnings.simplefilter("ignore", BagWarning)
            steps = step_report(args.bag, salvage=args.salvage,
                                configuration=record.configuration if record else None)
    except (OSError, ValueError, KeyError) as exc:
        print(f"analyse-bag: {exc}", file=sys.stderr)
        return 1
    origin_s = record.state_time_ns[0] / 1e9 if record is not None else 0.0
    gap_fields, gap_lines = _gap_fields(steps, summary, origin_s)
    for note in notes:
        print(f"analyse-bag: warning: {note}", file=sys.stderr)
    for part in damage:
        print(f"analyse-bag: missing from {part.path.parent}: {part}", file=sys.stderr)
    for line in gap_lines:
        print(f"analyse-bag: warning: {line}", file=sys.stderr)
    if args.json or args.stream:
        print(json.dumps({**summary, **_damage_fields(damage, notes), **gap_fields},
                         indent=2, default=float))
    else:
        print(f"{args.bag}: {summary['state_samples']} states over "
              f"{summary['duration_s']:.3f} s")
        print("\n".join(_key_metric_lines(summary)))
    if args.figure and record is not None:
        plot = (figures.plot_cyclic_comparison
                if _configured(record, "trajectory", "profile") == "cyclic"
                else figures.plot_step_responses)
        print(f"figure: {plot([(args.bag.name, record)], args.figure)}")
    return 0


def build_report_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="build-report",
                                description="Figures, report.md and metrics.json from the "
                                            "bags in <results>/bags, without running anything.")
    p.add_argument("--results", type=Path, default=Path("results"))
    args = p.parse_args(argv)
    if not (args.results / "bags").is_dir():
        print(f"build-report: no bags in {args.results / 'bags'}", file=sys.stderr)
        return 1
    outcome = build_report(args.results)
    print(claims_summary(outcome.verdicts))
    print(f"report: {outcome.report}\nmetrics: {outcome.metrics}")
    return 0


if __name__ == "__main__":
    raise SystemExit(analyse_main())
