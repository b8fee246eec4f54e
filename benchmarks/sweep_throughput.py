"""Sweep throughput on 1 and 2 local workers, and the scaling ratio (part of ``make bench``).

The points are the robustness study's (SMC, high-fidelity plant, 0.8 s step records). The
rate is counted from the first finished point to the last, so that the pool's start-up (spawned
interpreters importing numpy and scipy) is reported apart, as the wall time to the first
point. Rounds alternate 1 and 2 workers; the ratio is the median of each round's ratio.

    python -m benchmarks.sweep_throughput --points 40
"""
import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from experiment_runner.analysis import robustness
from experiment_runner.sweep import OK, run_local, run_sweep


def _timed(sweep, workers: int, output: Path) -> dict:
    arrivals: list[float] = []

    def runner(s, points):
        for row in run_local(s, points, workers):
            arrivals.append(time.perf_counter())
            yield row

    start = time.perf_counter()
    table = run_sweep(sweep, output, show_progress=False, runner=runner)
    assert all(row["status"] == OK for row in table.rows.values())
    return {"workers": workers, "points": len(arrivals),
            "points_per_s": (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]),
            "first_point_s": arrivals[0] - start, "wall_s": time.perf_counter() - start}


def measure(points: int = 40, rounds: int = 2) -> dict:
    size = robustness.StudySize(monte_carlo_points=points)
    sweep = robustness.study_sweeps(size)["smc"]
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            one = _timed(sweep, 1, Path(tmp) / f"one{r}")
            two = _timed(sweep, 2, Path(tmp) / f"two{r}")
            runs.append({"one": one, "two": two,
                         "scaling": two["points_per_s"] / one["points_per_s"]})
    return {"points": points, "rounds": runs,
            "points_per_s_1_worker": float(np.median([r["one"]["points_per_s"] for r in runs])),
            "points_per_s_2_workers": float(np.median([r["two"]["points_per_s"] for r in runs])),
            "scaling_2_over_1": float(np.median([r["scaling"] for r in runs])),
            "steps_per_point": sweep.experiment_for(sweep.points()[0]).steps}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sweep_throughput", description=__doc__.split("\n")[0])
    p.add_argument("--points", type=int, default=40)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    print(json.dumps(measure(args.points, args.rounds), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
