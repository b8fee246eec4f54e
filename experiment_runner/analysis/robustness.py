"""The report's robustness study, from sweeps (``experiment_runner.sweep``), and its figures.

- Monte Carlo of the SMC (K1 = 40) and the reduced PDF (1600 / -149.56) on the solid bench:
  the same Latin hypercube of plants for both (payload, friction coefficient, the bearings'
  lateral and vertical stiffness, the drive's computation delay), each controller keeping its
  nominal design; shown as distributions (empirical CDFs) of settling, vibration and tracking
  error, and the settling against the payload (the paper's loading claim).
- The K1 study of Fig. 12 as a map over K1 and the boundary layer phi1 (SMC, nominal plant).

The computation delay spans 0 to two periods, the longest the machine emulates (it holds the
last two commands, ``DriveParameters.split_delay``): drives slower than the nominal one-period
delay are in the study too.
``run-paper-experiments`` runs the default size; ``robustness-study --full`` the full one.
"""
import argparse
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiment_runner import paper
from experiment_runner.analysis import figures
from experiment_runner.analysis.report import ReportFigure
from experiment_runner.sweep import OK, Sweep, column, load_table, run_sweep
from servo_controller.laws.smc import SmcParameters

STUDY_DIRECTORY = "robustness"  # under the results folder: one sweep folder per study
MONTE_CARLO = {"smc": "smc_k40_high_fidelity", "pdf": "pdf_reduced_high_fidelity"}
K1_MAP = "k1_map"
SEED = 2026


@dataclass(frozen=True)
class StudySize:
    monte_carlo_points: int = 200  # per controller
    k1_values: int = 6
    phi1_values: int = 6
    record_s: float = 0.8  # after the step: settling (~0.4 s) and a window for the vibration


FULL = StudySize(monte_carlo_points=1000, k1_values=11, phi1_values=11)


def uncertain_plant(period_s: float) -> dict[str, list[float]]:
    """The Monte Carlo's ranges (--set names: [low, high]); nominal values in brackets."""
    return {"plant.platform.payload_mass_kg": [0.0, 5.0],  # [0]
            "plant.platform.mu_s": [0.001, 0.012],  # [0.003]
            "plant.platform.lateral_stiffness_n_m": [3e6, 4.8e7],  # [1.2e7], /4 to x4
            "plant.platform.vertical_stiffness_n_m": [3.75e6, 6e7],  # [1.5e7], /4 to x4
            "plant.drive.computation_delay_s": [0.0, 2.0 * period_s]}  # [one period]


def _base_experiment(name: str, size: StudySize) -> dict:
    settings = paper.PaperSettings(step_record_s=size.record_s)
    (recipe,) = paper.select(paper.paper_recipes(settings), [name])
    return recipe.experiment.to_dict()


def study_sweeps(size: StudySize = StudySize()) -> dict[str, Sweep]:
    """study name -> its sweep."""
    period = paper.PaperSettings().period_s
    sweeps = {controller: Sweep.from_dict({
        "experiment": _base_experiment(recipe, size),
        "random": {"samples": size.monte_carlo_points, "seed": SEED,
                   "latin_hypercube": uncertain_plant(period)}})
        for controller, recipe in MONTE_CARLO.items()}
    sweeps[K1_MAP] = Sweep.from_dict({
        "experiment": _base_experiment(MONTE_CARLO["smc"], size),
        "grid": {"controller_parameters.k1": np.linspace(16.0, 96.0, size.k1_values).tolist(),
                 "controller_parameters.phi1": np.linspace(0.04, 0.24,
                                                           size.phi1_values).tolist()}})
    return sweeps


def run_study(results_dir: Path, size: StudySize = StudySize(), *, workers: int = 1,
              scheduler: str | None = None, resume: bool = False,
              show_progress: bool = True) -> dict[str, Path]:
    """Run the three sweeps into results_dir/robustness/<study>/ (fresh unless resume)."""
    root = Path(results_dir) / STUDY_DIRECTORY
    if not resume:
        shutil.rmtree(root, ignore_errors=True)
    tables = {}
    for name, sweep in study_sweeps(size).items():
        if show_progress:
            print(f"robustness study {name}: {sweep.size} points", file=sys.stderr, flush=True)
        table = run_sweep(sweep, root / name, workers=workers, scheduler=scheduler,
                          resume=resume, show_progress=show_progress)
        tables[name] = table.path
    return tables


# ---------------------------------------------------------------- figures and the section

DISTRIBUTIONS = (  # (column, axis label, factor to the plotted unit, log axis); |values|
    ("travel.settling_time_s", "settling time, 2 % band (s)", 1.0, False),
    ("tracking.steady_state_error_m", "steady-state error, abs. mean (µm)", 1e6, True),
    ("vibration.y.rms", "travel vibration RMS, > 20 Hz (µm)", 1e6, True),
    ("vibration.yaw.rms", "yaw vibration RMS, > 20 Hz (µrad)", 1e6, True),
    ("tracking.rms_m", "tracking error RMS (mm)", 1e3, False),
)
SENSITIVITY = (DISTRIBUTIONS[0], DISTRIBUTIONS[1], DISTRIBUTIONS[3])
LABELS = {"smc": "SMC K1 = 40", "pdf": "PDF 1600 / -149.56"}


def _values(rows: list[dict], name: str, factor: float) -> np.ndarray:
    return np.abs(factor * column(rows, name))


def _ecdf(ax, values: np.ndarray, total: int, label: str) -> None:
    """The empirical CDF over all ``total`` points: unsettled or failed ones never arrive."""
    finite = np.sort(values[np.isfinite(values)])
    if finite.size:
        ax.step(finite, np.arange(1, finite.size + 1) / total, where="post",
                label=f"{label} ({finite.size}/{total})")


def plot_distributions(tables: dict[str, list[dict]], path: Path) -> Path:
    fig, axes = figures._new_figure(
        2, "Monte Carlo over payload, friction, bearing stiffness and delay", columns=3)
    for ax, (name, label, factor, log) in zip(axes, DISTRIBUTIONS, strict=False):
        for controller, rows in tables.items():
            _ecdf(ax, _values(rows, name, factor), len(rows), LABELS[controller])
        ax.set_xlabel(label, fontsize="small")
        ax.set_ylabel("fraction of the points")
        ax.set_ylim(0.0, 1.02)
        if log:
            ax.set_xscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="lower right")
    ax = axes[-1]
    for controller, rows in tables.items():
        ax.plot(column(rows, "plant.platform.payload_mass_kg"),
                column(rows, "travel.settling_time_s"), ".", markersize=3,
                label=LABELS[controller])
    ax.set_xlabel("payload (kg)", fontsize="small")
    ax.set_ylabel("settling time, 2 % band (s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small")
    return figures._save(fig, path)


def plot_sensitivity(tables: dict[str, list[dict]], path: Path) -> Path:
    """Each metric against each uncertain parameter: what drives the spread."""
    parameters = list(uncertain_plant(paper.PaperSettings().period_s))
    fig, axes = figures._new_figure(len(SENSITIVITY), "Monte Carlo: metric against parameter",
                                    columns=len(parameters))
    scales = {parameter: _axis_scale(tables, parameter) for parameter in parameters}
    for row_index, (name, label, factor, log) in enumerate(SENSITIVITY):
        for column_index, parameter in enumerate(parameters):
            ax = axes[row_index * len(parameters) + column_index]
            exponent = scales[parameter]
            for controller, rows in tables.items():
                ax.plot(column(rows, parameter) / 10.0 ** exponent,
                        _values(rows, name, factor), ".", markersize=2,
                        label=LABELS[controller])
            if log:
                ax.set_yscale("log")
            ax.tick_params(labelsize="x-small")
            ax.grid(True, alpha=0.3)
            if column_index == 0:
                ax.set_ylabel(label, fontsize="x-small")
            if row_index == len(SENSITIVITY) - 1:
                unit = f" (x 1e{exponent})" if exponent else ""
                ax.set_xlabel(parameter.rsplit(".", 1)[1] + unit, fontsize="x-small")
    axes[0].legend(fontsize="xx-small")
    return figures._save(fig, path)


def _axis_scale(tables: dict[str, list[dict]], parameter: str) -> int:
    """The power of ten a parameter's axis is drawn in: its largest value's, from 1e4 on (in
    the label: matplotlib's own offset text would sit on it)."""
    values = np.concatenate([column(rows, parameter) for rows in tables.values()])
    largest = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 0.0
    exponent = int(np.floor(np.log10(largest))) if largest > 0.0 else 0
    return exponent if exponent >= 4 else 0


MAP_PANELS = (("travel.settling_time_s", "settling time, 2 % band (s)", 1.0),
              ("travel.overshoot_fraction", "overshoot (%)", 100.0),
              ("vibration.yaw.rms", "yaw vibration RMS (µrad)", 1e6),
              ("command_force.motor_1.high_pass_rms_n", "force chattering, motor 1 (N RMS)",
               1.0))


def plot_k1_map(rows: list[dict], path: Path) -> Path:
    """One panel per metric over the (K1, phi1) grid; blank where a point failed."""
    k1 = sorted({float(row["controller_parameters.k1"]) for row in rows})
    phi1 = sorted({float(row["controller_parameters.phi1"]) for row in rows})
    fig, axes = figures._new_figure(2, "SMC over K1 and phi1 (Fig. 12 as a map), solid model",
                                    columns=2)
    for ax, (name, label, factor) in zip(axes, MAP_PANELS, strict=True):
        grid = np.full((len(phi1), len(k1)), np.nan)
        for row in rows:
            if row["status"] == OK and row.get(name):
                grid[phi1.index(float(row["controller_parameters.phi1"])),
                     k1.index(float(row["controller_parameters.k1"]))] = factor * float(row[name])
        mesh = ax.pcolormesh(k1, phi1, grid, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=label)
        for value in paper.SMC_GAINS_K1:
            ax.axvline(value, color="white", linewidth=0.6, alpha=0.7)
        ax.plot([paper.CHOSEN_K1], [SmcParameters().phi1], "w*", markersize=9)
        ax.set_xlabel("K1 (m/s²)")
        ax.set_ylabel("phi1 (m/s)")
    return figures._save(fig, path)


def _quantiles(rows: list[dict], name: str, factor: float) -> str:
    values = _values(rows, name, factor)
    finite = values[np.isfinite(values)]
    if not finite.size:
        return "none"
    low, median, high = np.percentile(finite, [10, 50, 90])
    return f"{median:.3g} ({low:.3g}-{high:.3g})"


def _failures(rows: list[dict]) -> str:
    failed = [row["status"] for row in rows if row["status"] != OK]
    if not failed:
        return "none failed"
    reasons = sorted(set(failed))
    return f"{len(failed)} failed ({'; '.join(reasons[:3])}{'; ...' if len(reasons) > 3 else ''})"


def report_section(results_dir: Path) -> list[str]:
    """The report's robustness section from the tables in results_dir/robustness (figures
    drawn into results_dir/figures); no lines if the study did not run."""
    results_dir = Path(results_dir)
    root = results_dir / STUDY_DIRECTORY
    tables = {name: load_table(root / name / "sweep.csv") for name in (*MONTE_CARLO, K1_MAP)
              if (root / name / "sweep.csv").is_file()}
    if not tables:
        return []
    lines = ["", "## Robustness (sweeps)", "",
             __doc__.split("\n\n")[1].strip(), ""]
    monte_carlo = {name: tables[name] for name in MONTE_CARLO if name in tables}
    drawn = []
    if monte_carlo:
        ranges = uncertain_plant(paper.PaperSettings().period_s)
        lines += ["Ranges: " + ", ".join(f"`{key}` {low:g}-{high:g}"
                                         for key, (low, high) in ranges.items()) + ".", ""]
        figure_dir = results_dir / "figures"
        drawn.append(ReportFigure(
            plot_distributions(monte_carlo, figure_dir / "robustness_monte_carlo.png"),
            "Monte Carlo: distributions of settling, vibration and tracking error (points that"
            " did not settle or failed never reach the top), and settling against payload"))
        drawn.append(ReportFigure(
            plot_sensitivity(monte_carlo, figure_dir / "robustness_sensitivity.png"),
            "Monte Carlo: settling, steady-state error and yaw vibration against each "
            "uncertain parameter"))
        lines += ["| metric: median (10-90 %) | " + " | ".join(LABELS[c] for c in monte_carlo)
                  + " |", "|---|" + "---|" * len(monte_carlo)]
        for name, label, factor, _ in DISTRIBUTIONS:
            lines.append(f"| {label} | " + " | ".join(_quantiles(rows, name, factor)
                                                      for rows in monte_carlo.values()) + " |")
        lines += ["| points | " + " | ".join(f"{len(rows)}, {_failures(rows)}"
                                             for rows in monte_carlo.values()) + " |", ""]
    if K1_MAP in tables:
        drawn.append(ReportFigure(
            plot_k1_map(tables[K1_MAP], results_dir / "figures" / "robustness_k1_map.png"),
            f"SMC over K1 and phi1 ({len(tables[K1_MAP])} points, "
            f"{_failures(tables[K1_MAP])}); white lines: the paper's K1 values, star: the "
            "chosen design"))
    for figure in drawn:
        lines += [f"![{figure.caption}]({Path(figure.path).relative_to(results_dir)})", "",
                  f"*{figure.caption}*", ""]
    lines += [f"Tables: `{STUDY_DIRECTORY}/<study>/sweep.csv` (one row per point, "
              "`run-sweep`'s format).", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    import os
    p = argparse.ArgumentParser(prog="robustness-study", description=__doc__.split("\n")[0])
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--full", action="store_true",
                   help=f"the full size ({FULL.monte_carlo_points} points per controller, a "
                        f"{FULL.k1_values} x {FULL.phi1_values} map)")
    p.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    p.add_argument("--scheduler", help="run on this Dask scheduler instead")
    p.add_argument("--resume", action="store_true")
    args = p.parse_args(argv)
    size = FULL if args.full else StudySize()
    try:
        run_study(args.results, size, workers=args.workers, scheduler=args.scheduler,
                  resume=args.resume)
    except ValueError as exc:
        print(f"robustness-study: {exc}", file=sys.stderr)
        return 2
    if (args.results / "bags").is_dir():  # the paper's report is there: rebuild it with this
        from experiment_runner.analyse_cli import build_report
        print(f"report: {build_report(args.results).report}")
    else:
        path = args.results / "robustness.md"
        path.write_text("\n".join(report_section(args.results)))
        print(f"report: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
