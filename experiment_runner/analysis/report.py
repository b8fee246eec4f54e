"""The results report: results/report.md for people, results/metrics.json for programs.

The report leads with the claims table (claim, paper value, measured value, the bag it was
measured from, holds yes/no/undecided), then the claims that do not hold with what was
measured, their counter-experiments (the same rule on the runs without the cause an
explanation names) and the explanation's numbers beside the bags', the undecided ones, and a
section per experiment with its key metrics and figures. An explanation is printed only
where a counter-experiment confirms it; the others are listed as unexplained. Paths in both
files are relative to the results directory, so it can be moved whole.
"""
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from experiment_runner.analysis.claims import (
    Claim,
    CounterExperiment,
    Prediction,
    Verdict,
    evaluate_claims,
    format_quantity,
)

TITLE = ("Reproduction of \"Solid modeling based servo system design for a high speed micro "
         "grinding machine\"")


class ReportFigure(NamedTuple):
    path: str | Path
    caption: str
    experiments: Sequence[str] = ()  # embedded in these experiments' sections; none: its own


KEY_METRICS = (  # (label, path in a summarise_run dict, unit; "%" for fractions)
    ("travel step", ("travel", "step_m"), "m"),
    ("settling time", ("travel", "settling_time_s"), "s"),
    ("settling band", ("travel", "settle_band_m"), "m"),
    ("overshoot", ("travel", "overshoot_fraction"), "%"),
    ("rise time (10-90 %)", ("travel", "rise_time_s"), "s"),
    ("tracking error RMS", ("tracking", "rms_m"), "m"),
    ("tracking error max", ("tracking", "max_abs_m"), "m"),
    ("steady-state error (mean, vibration window)", ("tracking", "steady_state_error_m"), "m"),
    *((f"vibration {signal} (half peak-to-peak)", ("vibration", signal, "half_peak_to_peak"),
       unit) for signal, unit in (("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"),
                                  ("pitch", "rad"), ("yaw", "rad"))),
    ("scale sync error max", ("sync", "max_abs_m"), "m"),
    ("force command above cut-off, motor 1 (RMS)",
     ("command_force", "motor_1", "high_pass_rms_n"), "N"),
    ("force command above cut-off, motor 2 (RMS)",
     ("command_force", "motor_2", "high_pass_rms_n"), "N"),
    ("peak applied force", ("peak_applied_force_n",), "N"),
)


def _relative(path, results_dir: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), results_dir.resolve())).as_posix()


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _holds_word(holds: bool | None) -> str:
    return {True: "yes", False: "no", None: "undecided"}[holds]


def _format(value, unit) -> str:
    if unit == "%":
        return "n/a" if value is None else f"{100 * value:.3g} %"
    return format_quantity(value, unit)


def _dig(summary: Mapping, path):
    for key in path:
        if not isinstance(summary, Mapping) or summary.get(key) is None:
            return None
        summary = summary[key]
    return summary


def _jsonable(value):
    """Plain JSON: numpy numbers and arrays as Python ones, nan and inf as null, paths as str."""
    if isinstance(value, Mapping):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return value.as_posix()
    return value


class _Context(NamedTuple):
    results_dir: Path
    runs_info: Mapping[str, Mapping[str, Any]]
    measured: Mapping[str, Any]

    def bag(self, name: str) -> str:
        """The experiment's bag relative to the results; else the name, marked as a derived
        entry of ``measured`` or as not run."""
        info = self.runs_info.get(name)
        if info is not None and info.get("bag") is not None:
            return _relative(info["bag"], self.results_dir)
        return f"{name} ({'derived' if name in self.measured else 'not run'})"

    def bags(self, verdict: Verdict) -> str:
        return "<br>".join(f"`{self.bag(name)}`" for name in verdict.bags)


def _claims_table(verdicts: Sequence[tuple[Claim, Verdict]], context: _Context) -> list[str]:
    lines = ["| claim | paper value | measured | bag | holds |", "|---|---|---|---|---|"]
    for claim, verdict in verdicts:
        lines.append(f"| **{claim.id}**: {_cell(claim.text)} | {_cell(claim.paper_value)} | "
                     f"{_cell(verdict.measured)} | {context.bags(verdict)} | "
                     f"{_holds_word(verdict.holds)} |")
    counts = {word: sum(_holds_word(v.holds) == word for _, v in verdicts)
              for word in ("yes", "no", "undecided")}
    return lines + ["", f"{counts['yes']} hold, {counts['no']} do not, "
                        f"{counts['undecided']} undecided."]


class _Disagreement(NamedTuple):
    """A claim that does not hold, with its counter-experiments and its explanation's numbers."""

    claim: Claim
    verdict: Verdict
    counters: list[dict]  # {"removes", "bags", "measured", "holds"}
    predictions: list[dict]  # Prediction.compare

    @property
    def explained(self) -> bool:
        return any(counter["holds"] for counter in self.counters)


def _disagreement(claim, verdict, counters: Sequence[CounterExperiment],
                  predictions: Sequence[Prediction], context: "_Context") -> _Disagreement:
    entries = []
    for counter in counters:
        result = counter.evaluate(claim, context.measured)
        entries.append({"removes": counter.removes,
                        "bags": [context.bag(name) for name in result.bags],
                        "measured": result.measured, "holds": result.holds})
    return _Disagreement(claim, verdict, entries,
                         [prediction.compare(context.measured) for prediction in predictions])


def _agreement_word(agrees: bool | None) -> str:
    return {True: "agrees", False: "DISAGREES", None: "not measured"}[agrees]


def _disagreements(failing: Sequence[_Disagreement], explanations: Mapping[str, str]
                   ) -> list[str]:
    lines = ["## Where our model disagrees with the paper, and why", ""]
    if not failing:
        return lines + ["Every decided claim holds.", ""]
    for entry in failing:
        claim, verdict = entry.claim, entry.verdict
        lines += [f"### {claim.id}", "", claim.text, "",
                  f"- paper: {claim.paper_value}", f"- measured: {verdict.measured}",
                  f"- how it was decided, and the details: {verdict.note}"]
        for counter in entry.counters:
            bags = ", ".join(f"`{bag}`" for bag in counter["bags"])
            lines.append(f"- counter-experiment without {counter['removes']}: "
                         f"{counter['measured']} ({bags}): holds "
                         f"{_holds_word(counter['holds'])}")
        lines += [f"- explanation's number: {p['text']}: {_agreement_word(p['agrees'])}"
                  for p in entry.predictions]
        if entry.explained and claim.id in explanations:
            lines.append(f"- why (confirmed by the counter-experiment): "
                         f"{explanations[claim.id]}")
        elif entry.counters:
            lines.append("- unexplained: removing the cause we named does not make the claim "
                         "hold, so that explanation is wrong or incomplete")
        else:
            lines.append("- unexplained: no counter-experiment")
        lines.append("")
    unexplained = [entry.claim.id for entry in failing if not entry.explained]
    lines += [f"Unexplained: {', '.join(unexplained) if unexplained else 'none'}.", ""]
    return lines


def _undecided(verdicts) -> list[str]:
    lines = ["## Claims we could not decide", ""]
    open_claims = [(claim, verdict) for claim, verdict in verdicts if verdict.holds is None]
    if not open_claims:
        return lines + ["None.", ""]
    return lines + [f"- **{claim.id}**: {verdict.note}" for claim, verdict in open_claims] + [""]


def _figure_lines(figure: ReportFigure, context: _Context) -> list[str]:
    return [f"![{figure.caption}]({_relative(figure.path, context.results_dir)})", "",
            f"*{figure.caption}*", ""]


def _experiment_section(name, summary, figures, context: _Context) -> list[str]:
    info = context.runs_info.get(name, {})
    lines = [f"### {name}", "", f"Bag: `{context.bag(name)}`", ""]
    lines += [f"- {key}: {_cell(value)}" for key, value in info.items() if key != "bag"]
    if summary is None:
        lines += ["", "Not measured.", ""]
    else:
        lines += ["", "| metric | value |", "|---|---|"]
        for label, path, unit in KEY_METRICS:
            value = _dig(summary, path)
            if value is not None:
                lines.append(f"| {label} | {_format(value, unit)} |")
            elif path == ("travel", "settling_time_s") and _dig(summary, ("travel",)):
                lines.append(f"| {label} | not settled |")
        start, end = summary["vibration_window_s"]
        lines += ["", f"Vibration window: {start:.3f}-{end:.3f} s "
                      f"({summary['vibration_window_basis']}).", ""]
    for figure in figures:
        lines += _figure_lines(figure, context)
    return lines


def _failing_fields(entry: _Disagreement | None) -> dict:
    """metrics.json's counter-experiments, explanation numbers and "explained" of a claim that
    does not hold (nothing for the others)."""
    if entry is None:
        return {}
    return {"counter_experiments": entry.counters,
            "explanation_numbers": [
                {key: p[key] for key in ("quantity", "predicted", "measured", "experiment",
                                         "agrees")} for p in entry.predictions],
            "explained": entry.explained}


def write_report(results_dir, measured: Mapping[str, Any], claims: Sequence[Claim],
                 figures: Sequence[ReportFigure], runs_info: Mapping[str, Mapping[str, Any]],
                 *, explanations: Mapping[str, str] | None = None,
                 counter_experiments: Mapping[str, Sequence[CounterExperiment]] | None = None,
                 predictions: Mapping[str, Sequence[Prediction]] | None = None
                 ) -> tuple[Path, Path]:
    """Write results_dir/report.md and results_dir/metrics.json; return their paths.

    ``measured``: experiment name -> ``summarise_run`` dict, plus derived entries (e.g.
    "reduction"; any name not in runs_info counts as derived); ``runs_info``: experiment
    name -> {"bag": path, and anything worth showing, e.g. controller, plant, gains};
    ``figures``: ``ReportFigure``s (or (path, caption, experiments) tuples);
    ``explanations``: claim id -> why it does not hold, written by someone who knows the
    model, shown only where one of ``counter_experiments`` (claim id -> the runs without the
    cause it names) makes the claim hold; ``predictions``: claim id -> the explanation's
    numbers, compared with the bags'.
    """
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    context = _Context(results_dir, runs_info, measured)
    verdicts = evaluate_claims(claims, measured)
    failing = {claim.id: _disagreement(claim, verdict,
                                       (counter_experiments or {}).get(claim.id, ()),
                                       (predictions or {}).get(claim.id, ()), context)
               for claim, verdict in verdicts if verdict.holds is False}
    figures = [ReportFigure(*figure) for figure in figures]
    experiments = list(runs_info)

    lines = [f"# {TITLE}", "",
             "Every measured value below comes from the bag named beside it; paths are relative "
             "to this file. The metrics' definitions are in experiment_runner/analysis/"
             "metrics.py, the claims' checks in experiment_runner/analysis/claims.py.", "",
             "## Claims", "", *_claims_table(verdicts, context), "",
             *_disagreements(list(failing.values()), explanations or {}),
             *_undecided(verdicts),
             "## Experiments", ""]
    for name in experiments:
        own = [figure for figure in figures if name in figure.experiments]
        lines += _experiment_section(name, measured.get(name), own, context)
    unattached = [figure for figure in figures
                  if not any(name in experiments for name in figure.experiments)]
    if unattached:
        lines += ["## Other figures", ""]
        for figure in unattached:
            lines += _figure_lines(figure, context)
    report_path = results_dir / "report.md"
    report_path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")

    payload = {
        "experiments": {name: {"bag": context.bag(name),
                               "info": {k: v for k, v in runs_info[name].items() if k != "bag"},
                               "metrics": measured.get(name)} for name in experiments},
        "derived": {name: value for name, value in measured.items() if name not in runs_info},
        "claims": [{"id": claim.id, "text": claim.text, "paper_value": claim.paper_value,
                    "measured": verdict.measured, "holds": verdict.holds,
                    "bags": [context.bag(name) for name in verdict.bags],
                    "note": verdict.note, **_failing_fields(failing.get(claim.id))}
                   for claim, verdict in verdicts],
        "figures": [{"path": _relative(figure.path, results_dir), "caption": figure.caption,
                     "experiments": list(figure.experiments)} for figure in figures],
    }
    metrics_path = results_dir / "metrics.json"
    metrics_path.write_text(json.dumps(_jsonable(payload), indent=2, allow_nan=False,
                                       ensure_ascii=False) + "\n", encoding="utf-8")
    return report_path, metrics_path
