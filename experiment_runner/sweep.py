"""Sweeps and Monte Carlo studies of one experiment, run in-process (no rclpy at import).

A sweep is an experiment and axes in the runner's ``--set`` names: ``grid`` (every
combination of the listed values) and/or ``random`` (``samples`` points, ``seed``, drawn
independently from ``uniform: {name: [low, high]}`` or stratified by a Latin hypercube,
``latin_hypercube: {name: [low, high]}``). With both, every grid combination is crossed with
every random sample. Every point is drawn up front from the seed and gets its own seed
(``SeedSequence([seed, point])``, set into ``seed_key``, the base vibration's by default), so a
point's result depends on nothing but its index: not on the worker, the order or a restart.

Each point runs with ``experiment_runner.inprocess.run_in_process`` (the computation of the
lockstep graph, bit for bit) and is analysed by ``analyse_cli.summarise`` (what ``analyse-bag
--json`` prints); the numeric metrics, flattened with dots, become one row of the table. A
point that fails (invalid value, plant fault, an exception, a worker lost for good) gets its
one-line reason as ``status`` and the sweep goes on. So does a run whose drives or servo alarm
latched (``alarm: <what, when>``): the graph's runner would end it there, and in-process it
goes on without force, so its metrics (kept in the row) are those of a stopped machine.
"""
import copy
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiment_runner.experiment import (
    Experiment,
    from_yaml_file,
    set_setting,
    setting_names,
)

TABLE_FILE = "sweep.csv"
MANIFEST_FILE = "sweep.json"  # the sweep a table belongs to: --resume checks it
FIXED_COLUMNS = ("point", "seed", "status")
OK = "ok"
DEFAULT_SEED_KEY = "plant.disturbances.seed"
RANDOM_METHODS = ("uniform", "latin_hypercube")


@dataclass(frozen=True)
class Point:
    index: int
    settings: dict[str, Any]  # --set name -> value
    seed: int


@dataclass(frozen=True)
class Sweep:
    experiment: dict[str, Any]  # the content of an experiment file
    grid: dict[str, list] = field(default_factory=dict)
    samples: int = 0
    seed: int = 0
    method: str = "uniform"  # how the random axes are drawn: one of RANDOM_METHODS
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)  # random axes
    seed_key: str | None = DEFAULT_SEED_KEY

    def __post_init__(self) -> None:
        base = Experiment.from_dict(self.experiment)  # ValueError naming a bad key
        known = setting_names(base)
        for axis in ("grid", "random"):
            names = self.grid if axis == "grid" else self.ranges
            for name in names:
                if name not in known:
                    raise ValueError(f"{axis}.{name}: not a setting of the experiment")
        for name, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"grid.{name}: expected a non-empty list of values")
        for name, bounds in self.ranges.items():
            if not (len(bounds) == 2 and all(isinstance(b, (int, float)) and math.isfinite(b)
                                              for b in bounds) and bounds[0] <= bounds[1]):
                raise ValueError(f"random.{self.method}.{name}: expected [low, high] with "
                                 f"low <= high, got {list(bounds)}")
        both = set(self.grid) & set(self.ranges)
        if both:
            raise ValueError(f"{sorted(both)[0]}: on the grid and random at once")
        if self.ranges and self.samples < 1:
            raise ValueError("random.samples: must be at least 1")
        if self.samples and not self.ranges:
            raise ValueError(f"random: samples without axes (give {' or '.join(RANDOM_METHODS)})")
        if self.method not in RANDOM_METHODS:
            raise ValueError(f"random: {self.method!r} is not one of {', '.join(RANDOM_METHODS)}")
        if self.seed_key is not None and self.seed_key not in known:
            raise ValueError(f"seed_key.{self.seed_key}: not a setting of the experiment")
        if not self.grid and not self.ranges:
            raise ValueError("a sweep needs a grid or random axes")

    @property
    def keys(self) -> list[str]:
        """The swept --set names, in the table's column order."""
        return [*self.grid, *self.ranges]

    @property
    def size(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * max(self.samples, 1)

    def points(self) -> list[Point]:
        grid = list(itertools.product(*self.grid.values()))
        draws = self._draws()
        points = []
        for index, (combination, draw) in enumerate(itertools.product(grid, draws)):
            settings = {**dict(zip(self.grid, combination, strict=True)),
                        **dict(zip(self.ranges, draw, strict=True))}
            seed = int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0] >> 1)
            points.append(Point(index, settings, seed))
        return points

    def _draws(self) -> list[tuple[float, ...]]:
        if not self.ranges:
            return [()]
        low, high = (np.array([b[i] for b in self.ranges.values()], float) for i in (0, 1))
        rng = np.random.default_rng(self.seed)
        if self.method == "latin_hypercube":
            from scipy.stats import qmc
            unit = qmc.LatinHypercube(d=len(self.ranges), seed=rng).random(self.samples)
        else:
            unit = rng.random((self.samples, len(self.ranges)))
        return [tuple(float(v) for v in row) for row in low + unit * (high - low)]

    def experiment_for(self, point: Point) -> Experiment:
        data = copy.deepcopy(self.experiment)
        data["name"] = f"{data['name']}_p{point.index:05d}"
        if self.seed_key is not None and self.seed_key not in point.settings:
            set_setting(data, self.seed_key, point.seed)
        for name, value in point.settings.items():
            set_setting(data, name, value)
        return Experiment.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"experiment": self.experiment, "seed_key": self.seed_key}
        if self.grid:
            out["grid"] = self.grid
        if self.ranges:
            out["random"] = {"samples": self.samples, "seed": self.seed,
                             self.method: {k: list(v) for k, v in self.ranges.items()}}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Sweep":
        unknown = sorted(set(data) - {"experiment", "grid", "random", "seed_key"})
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown key in the sweep")
        if not isinstance(data.get("experiment"), dict):
            raise ValueError("experiment: the sweep needs an experiment (a mapping)")
        random = dict(data.get("random") or {})
        methods = [m for m in RANDOM_METHODS if m in random]
        if len(methods) > 1:
            raise ValueError(f"random: give {' or '.join(RANDOM_METHODS)}, not both")
        extra = sorted(set(random) - {"samples", "seed", *RANDOM_METHODS})
        if extra:
            raise ValueError(f"random.{extra[0]}: unknown key")
        method = methods[0] if methods else "uniform"
        ranges = random.get(method) or {}
        if not isinstance(ranges, dict) or not isinstance(data.get("grid") or {}, dict):
            raise ValueError("grid and random axes are mappings of --set names")
        return cls(experiment=data["experiment"], grid=dict(data.get("grid") or {}),
                   samples=int(random.get("samples", 0)), seed=int(random.get("seed", 0)),
                   method=method, ranges={k: tuple(v) if isinstance(v, list) else (v,)
                                          for k, v in ranges.items()},
                   seed_key=data.get("seed_key", DEFAULT_SEED_KEY))

    @classmethod
    def from_file(cls, path: Path) -> "Sweep":
        return from_yaml_file(cls.from_dict, path, "sweep")

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------- one point


def numeric_metrics(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """The numeric leaves of ``summarise``'s dict under dotted names (booleans as 0/1, list
    items by index, None kept as a missing value); text is left out."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(numeric_metrics(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            out.update(numeric_metrics(dict(enumerate(value)), f"{name}."))
        elif isinstance(value, bool):
            out[name] = int(value)
        elif value is None or isinstance(value, (int, float, np.integer, np.floating)):
            out[name] = value
    return out


def cell(value: Any) -> str:
    """A table cell: exact for floats (repr round-trips), empty for a missing value."""
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def point_row(sweep: Sweep, point: Point, metrics: Mapping[str, Any] | None,
              status: str = OK) -> dict[str, str]:
    row = {"point": str(point.index), "seed": str(point.seed), "status": status}
    row.update({name: cell(value) for name, value in point.settings.items()})
    row.update({name: cell(value) for name, value in (metrics or {}).items()})
    return row


def evaluate(sweep: Sweep, point: Point) -> dict[str, str]:
    """Run one point in-process and analyse it: its table row (never raises)."""
    from experiment_runner.analyse_cli import summarise  # heavy: only where points run
    from experiment_runner.inprocess import first_alarm, run_in_process
    try:
        record = run_in_process(sweep.experiment_for(point))
        alarm = first_alarm(record)
        status = OK if alarm is None else f"alarm: {alarm}"
        return point_row(sweep, point, numeric_metrics(summarise(record)), status)
    except Exception as exc:  # noqa: BLE001 - a failed point is a row, not the sweep's end
        return point_row(sweep, point, None, one_line(exc))


# ---------------------------------------------------------------- where points run


def run_local(sweep: Sweep, points: list[Point], workers: int) -> Iterator[dict[str, str]]:
    """Rows as they finish, from a pool of ``workers`` processes (in this one if 1)."""
    if workers == 1:
        yield from (evaluate(sweep, point) for point in points)
        return
    # spawn: the caller may hold DDS threads (a graph run before), which fork would copy
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = {pool.submit(evaluate, sweep, point): point for point in points}
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # noqa: BLE001 - the pool lost the worker
                yield point_row(sweep, futures[future], None, one_line(exc))


def run_on_dask(sweep: Sweep, points: list[Point], scheduler: str
                ) -> Iterator[dict[str, str]]:
    """Rows as they finish on an existing Dask cluster. The scheduler reruns the points of a
    worker that dies; a point whose workers keep dying fails with KilledWorker as its status.
    The workers need this package installed (the same version: a point is run by its code)."""
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed
    with Client(scheduler, timeout="30s") as client:
        futures = {client.submit(evaluate, sweep, point, pure=False,
                                 key=f"sweep-{sweep.digest()[:12]}-{point.index}"): point
                   for point in points}
        for future in dask_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker
                yield point_row(sweep, futures[future], None, one_line(exc))


# ---------------------------------------------------------------- the table


class SweepTable:
    """DIR/sweep.csv, one row per point, written as points finish (a new column rewrites the
    file with the wider header) and sorted by point at the end."""

    def __init__(self, path: Path, leading: list[str]) -> None:
        self.path = path
        self.columns = list(leading)
        self.rows: dict[int, dict[str, str]] = {}
        if path.is_file():
            with path.open(newline="") as stream:
                reader = csv.DictReader(stream)
                self.columns += [c for c in reader.fieldnames or () if c not in self.columns]
                self.rows = {int(row["point"]): row for row in reader}

    def add(self, row: dict[str, str]) -> None:
        self.rows[int(row["point"])] = row
        new = [name for name in row if name not in self.columns]
        if new or not self.path.is_file():
            self.columns += new
            self._rewrite(list(self.rows.values()))
        else:
            with self.path.open("a", newline="") as stream:
                csv.DictWriter(stream, self.columns).writerow(row)

    def finish(self) -> None:
        self._rewrite([self.rows[i] for i in sorted(self.rows)])

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        temporary = self.path.with_suffix(".tmp")
        with temporary.open("w", newline="") as stream:
            writer = csv.DictWriter(stream, self.columns)
            writer.writeheader()
            writer.writerows(rows)
        temporary.replace(self.path)


class Progress:
    """One line a second: points done, failed, elapsed and time left."""

    def __init__(self, total: int, already: int, enabled: bool) -> None:
        self.total, self.already, self.enabled = total, already, enabled
        self.start = self._last = time.monotonic()

    def show(self, done: int, failed: int, final: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not final and now - self._last < 1.0):
            return
        self._last = now
        elapsed = now - self.start
        ran = done - self.already
        left = (self.total - done) * elapsed / ran if ran else float("nan")
        print(f"sweep: {done}/{self.total} points ({100 * done / self.total:5.1f} %), "
              f"{failed} failed, {elapsed:.0f} s, "
              f"{'done' if final else f'about {left:.0f} s left'}", file=sys.stderr, flush=True)


def open_output(sweep: Sweep, output: Path, resume: bool) -> SweepTable:
    """The table in ``output``, refusing to overwrite one or to resume another sweep's."""
    output.mkdir(parents=True, exist_ok=True)
    table, manifest = output / TABLE_FILE, output / MANIFEST_FILE
    if table.exists() and not resume:
        raise ValueError(f"{table}: exists already; --resume to continue it, or another --output")
    if resume and manifest.is_file():
        if json.loads(manifest.read_text()).get("digest") != sweep.digest():
            raise ValueError(f"{manifest}: a different sweep ran in {output}; not resuming it")
    manifest.write_text(json.dumps({"digest": sweep.digest(), "points": sweep.size,
                                    "sweep": sweep.to_dict()}, indent=2))
    return SweepTable(table, ["point", *sweep.keys, "seed", "status"])


def run_sweep(sweep: Sweep, output: Path, *, workers: int = 1, scheduler: str | None = None,
              resume: bool = False, show_progress: bool = True,
              runner: Callable[[Sweep, list[Point]], Iterable[dict[str, str]]] | None = None
              ) -> SweepTable:
    """Run every point not yet in the table; the table, complete and sorted by point."""
    table = open_output(sweep, Path(output), resume)
    todo = [point for point in sweep.points() if point.index not in table.rows]
    if runner is None:
        runner = ((lambda s, p: run_on_dask(s, p, scheduler)) if scheduler
                  else (lambda s, p: run_local(s, p, workers)))
    progress = Progress(sweep.size, sweep.size - len(todo), show_progress)
    failed = sum(row["status"] != OK for row in table.rows.values())
    for row in runner(sweep, todo):
        table.add(row)
        failed += row["status"] != OK
        progress.show(len(table.rows), failed)
    table.finish()
    progress.show(len(table.rows), failed, final=True)
    return table


# ---------------------------------------------------------------- points through the graph


@dataclass(frozen=True)
class RecordedPoint:
    point: int
    bag: Path
    differences: list[str]  # metric names whose graph value differs from the table's


def chosen_points(table: SweepTable, count: int) -> list[int]:
    """``count`` completed points spread evenly over the table (first and last included)."""
    ok = sorted(i for i, row in table.rows.items() if row["status"] == OK)
    if count <= 0 or not ok:
        return []
    picks = np.unique(np.linspace(0, len(ok) - 1, min(count, len(ok))).round().astype(int))
    return [ok[i] for i in picks]


def record_points(sweep: Sweep, table: SweepTable, count: int, output: Path,
                  show_progress: bool = True) -> list[RecordedPoint]:
    """Run ``count`` chosen points through the real graph into bags (output/bags/) and compare
    their metrics with the table's in-process ones: they must be equal, digit for digit."""
    from experiment_runner.analyse_cli import summarise
    from experiment_runner.bag.reader import load_run
    from experiment_runner.graph import RunOptions, run_experiment
    points = {point.index: point for point in sweep.points()}
    recorded = []
    for index in chosen_points(table, count):
        experiment = sweep.experiment_for(points[index])
        bag = output / "bags" / experiment.name
        run_experiment(experiment, bag, output / "logs" / experiment.name,
                       RunOptions(show_progress=show_progress))
        graph_row = point_row(sweep, points[index], numeric_metrics(summarise(load_run(bag))))
        row = table.rows[index]
        differences = sorted(name for name in set(row) | set(graph_row)
                             if row.get(name, "") != graph_row.get(name, ""))
        recorded.append(RecordedPoint(index, bag, differences))
    (output / "recorded.json").write_text(json.dumps(
        [{**dataclasses.asdict(r), "bag": str(r.bag)} for r in recorded], indent=2))
    return recorded


def load_table(path: Path) -> list[dict[str, str]]:
    """A sweep table's rows (text cells), in point order."""
    with Path(path).open(newline="") as stream:
        return sorted(csv.DictReader(stream), key=lambda row: int(row["point"]))


def column(rows: list[dict[str, str]], name: str) -> np.ndarray:
    """One numeric column of the completed rows (NaN where missing)."""
    return np.array([float(row[name]) if row.get(name) else np.nan for row in rows
                     if row["status"] == OK])


# ---------------------------------------------------------------- command line


def parser():
    import argparse
    import os
    p = argparse.ArgumentParser(
        prog="run-sweep", description="A sweep or Monte Carlo study of one experiment, "
        "in-process on every core or on a Dask cluster, into DIR/sweep.csv.",
        epilog=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="sweep YAML: experiment, grid and/or random")
    p.add_argument("--output", type=Path, required=True, help="folder for sweep.csv")
    p.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)),
                   help="local worker processes (default: every core, %(default)s)")
    p.add_argument("--scheduler", help="run on this Dask scheduler (tcp://host:port) instead")
    p.add_argument("--resume", action="store_true", help="skip the points already in the table")
    p.add_argument("--record", type=int, default=0, metavar="K",
                   help="also run K chosen points through the graph, record them as bags and "
                        "check their metrics equal the in-process ones")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.workers < 1:
            raise ValueError(f"--workers: must be at least 1, got {args.workers}")
        if args.record < 0:
            raise ValueError(f"--record: must be at least 0, got {args.record}")
        sweep = Sweep.from_file(args.sweep)
        table = run_sweep(sweep, args.output, workers=args.workers, scheduler=args.scheduler,
                          resume=args.resume, show_progress=not args.quiet)
    except ValueError as exc:
        print(f"run-sweep: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. no scheduler at that address
        print(f"run-sweep: {one_line(exc)}", file=sys.stderr)
        return 1
    failed = sum(row["status"] != OK for row in table.rows.values())
    print(f"{len(table.rows)} points ({failed} failed) -> {table.path}")
    if not args.record:
        return 0
    from experiment_runner.processes import GraphError
    try:
        recorded = record_points(sweep, table, args.record, args.output, not args.quiet)
    except GraphError as exc:
        print(f"run-sweep: graph run failed: {exc}", file=sys.stderr)
        return 1
    for entry in recorded:
        verdict = ("metrics equal the in-process run" if not entry.differences else
                   f"DIFFERS in {', '.join(entry.differences[:5])}")
        print(f"point {entry.point}: {entry.bag}: {verdict}")
    return 1 if any(entry.differences for entry in recorded) else 0


if __name__ == "__main__":
    raise SystemExit(main())
