"""``run-paper-experiments``: every experiment of the paper through the graph, then the report.

Examples::

    run-paper-experiments --results results                    # what `make run` does
    run-paper-experiments --list                                # the experiments, no run
    run-paper-experiments --results /tmp/quick --budget 0.5    # every record half as long
    run-paper-experiments --results /tmp/two --only smc_k40_high_fidelity cyclic_smc
    run-paper-experiments --set step_amplitude_m=0.005 --set cycles=3

Each experiment (``experiment_runner.paper``) runs through the real node graph in lockstep
and is recorded into <results>/bags/<name>/ (node logs in <results>/logs/<name>/); then every
bag is analysed, the figures are drawn into <results>/figures/, and <results>/report.md and
<results>/metrics.json are written (``build-report`` redoes that part alone). The run starts
from scratch: those outputs and <results>/runs.json are removed first, nothing else is.

Exit codes: 0 every experiment ran; 1 one failed (the run stops there; the report covers what
ran and marks the failed one), or SIGINT or SIGTERM stopped the set (the running experiment's
bag is closed and complete, runs.json says what ran, no report: ``build-report`` makes it);
2 invalid arguments.
"""
import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

from experiment_runner import paper
from experiment_runner.analyse_cli import RUNS_FILE, build_report, claims_summary
from experiment_runner.analysis import robustness
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import GraphError
from platform_sim.stopping import stop_on_signals, stop_requested

OWNED_DIRECTORIES = ("bags", "logs", "figures", robustness.STUDY_DIRECTORY)
OWNED_FILES = ("report.md", "metrics.json", RUNS_FILE)


def _clean(results: Path) -> None:
    for name in OWNED_DIRECTORIES:
        shutil.rmtree(results / name, ignore_errors=True)
    for name in OWNED_FILES:
        (results / name).unlink(missing_ok=True)


def _write_runs(results: Path, settings: paper.PaperSettings, budget: float,
                statuses: dict) -> None:
    """runs.json, rewritten after every run so that an interrupted set is still reported."""
    path = results / RUNS_FILE
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps({"settings": dataclasses.asdict(settings),
                                     "budget": budget, "runs": statuses}, indent=2))
    temporary.replace(path)


def _listing(recipes: list[paper.Recipe]) -> str:
    lines = [f"{'experiment':40} {'controller':10} {'plant':14} {'steps':>6}"]
    for recipe in recipes:
        e = recipe.experiment
        lines.append(f"{e.name:40} {e.controller:10} {e.plant.fidelity:14} {e.steps:6d}")
    total = sum(recipe.experiment.steps for recipe in recipes)
    lines.append(f"{len(recipes)} experiments, {total} steps, about "
                 f"{paper.estimate_wall_s(recipes):.0f} s through the graph on this machine")
    return "\n".join(lines)


class _Schedule:
    """Elapsed time and time left over the set, the estimate corrected by the runs so far."""

    def __init__(self, recipes: list[paper.Recipe]) -> None:
        self.recipes = recipes
        self.start = time.monotonic()
        self.estimated_done = 0.0

    def line(self, index: int) -> str:
        elapsed = time.monotonic() - self.start
        left = paper.estimate_wall_s(self.recipes[index:])
        if self.estimated_done:
            left *= elapsed / self.estimated_done
        return f"elapsed {elapsed:.0f} s, about {left:.0f} s left"

    def finished(self, recipe: paper.Recipe) -> None:
        self.estimated_done += paper.estimate_wall_s([recipe])


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run-paper-experiments",
                                description=__doc__.split("\n\n")[0].strip("`"),
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", type=Path, default=Path("results"),
                   help="folder for bags/, logs/, figures/, report.md, metrics.json")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these experiments")
    p.add_argument("--budget", type=float, default=1.0,
                   help="factor on every record's length (default 1: the whole set in about "
                        "4 minutes on 2 cores)")
    p.add_argument("--set", action="append", default=[], metavar="SETTING=VALUE",
                   help="change one PaperSettings field, e.g. cycles=3 or step_amplitude_m=0.005")
    p.add_argument("--study-points", type=int, default=robustness.StudySize().monte_carlo_points,
                   help="Monte Carlo points per controller of the robustness study, run "
                        "in-process on every core after the graph runs unless --only is given "
                        "(0: no study; `robustness-study --full` runs the full size)")
    p.add_argument("--list", action="store_true", help="list the experiments and exit")
    p.add_argument("--quiet", action="store_true", help="no per-second progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    stop_on_signals()
    try:
        return _run(parser().parse_args(argv))
    except KeyboardInterrupt:  # outside an experiment: cleaning up, or building the report
        print("run-paper-experiments: interrupted", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    try:
        if args.study_points < 0:
            raise ValueError(f"--study-points: must be at least 0, got {args.study_points}")
        if any("=" not in item for item in args.set):
            raise ValueError("--set needs SETTING=VALUE")
        overrides = dict(item.split("=", 1) for item in args.set)
        settings = paper.PaperSettings().scaled(args.budget).with_overrides(overrides)
        recipes = paper.select(paper.paper_recipes(settings), args.only)
    except ValueError as exc:
        print(f"run-paper-experiments: invalid arguments: {exc}", file=sys.stderr)
        return 2
    if args.list:
        print(_listing(recipes))
        return 0
    results = args.results
    _clean(results)
    results.mkdir(parents=True, exist_ok=True)
    print(_listing(recipes), flush=True)
    statuses = {recipe.name: {"status": "not run (an earlier experiment failed)"}
                for recipe in recipes}
    schedule = _Schedule(recipes)
    failure = ""
    options = RunOptions(show_progress=not args.quiet)
    for index, recipe in enumerate(recipes):
        steps = recipe.experiment.steps
        print(f"[{index + 1}/{len(recipes)}] {recipe.name}: {recipe.purpose}; {steps} steps "
              f"({schedule.line(index)})", flush=True)
        try:
            result = run_experiment(recipe.experiment, results / "bags" / recipe.name,
                                    results / "logs" / recipe.name, options)
        except (GraphError, KeyboardInterrupt) as exc:  # interrupted in the loop or not
            failure = str(exc) or f"{recipe.name}: interrupted"
            statuses[recipe.name] = {"status": f"FAILED: {failure}", "steps": steps}
            _write_runs(results, settings, args.budget, statuses)
            break
        statuses[recipe.name] = {"status": "completed", "steps": result.steps,
                                 "wall_s": round(result.wall_s, 2)}
        _write_runs(results, settings, args.budget, statuses)
        schedule.finished(recipe)
        print(f"[{index + 1}/{len(recipes)}] {recipe.name}: {result.steps} steps in "
              f"{result.wall_s:.1f} s", flush=True)
    _write_runs(results, settings, args.budget, statuses)
    if stop_requested():
        print(f"run-paper-experiments: {failure}; the bags so far are closed, "
              f"`build-report --results {results}` reports them", file=sys.stderr)
        return 1
    if args.study_points > 0 and not args.only:
        robustness.run_study(results, robustness.StudySize(args.study_points),
                             workers=len(os.sched_getaffinity(0)), show_progress=not args.quiet)
    print(f"analysing {sum(s['status'] == 'completed' for s in statuses.values())} bags",
          flush=True)
    outcome = build_report(results)
    print(claims_summary(outcome.verdicts))
    print(f"report: {outcome.report}\nmetrics: {outcome.metrics}\n"
          f"total: {time.monotonic() - schedule.start:.0f} s", flush=True)
    if failure:
        print(f"run-paper-experiments: {failure}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
