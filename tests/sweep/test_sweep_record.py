"""run-sweep --record: chosen points also run through the real graph into bags, and their
metrics equal the in-process table's digit for digit (a changed cell is caught)."""
import json

import pytest
import yaml
from sweep_cases import EXPERIMENT

from experiment_runner import sweep as sweeps
from experiment_runner.bag.reader import load_run

pytestmark = pytest.mark.graph

GRID = {"experiment": EXPERIMENT, "grid": {"controller_parameters.pk1v": [1200.0, 2400.0, 3200.0]}}


def test_recorded_points_equal_their_in_process_rows(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(GRID))
    output = tmp_path / "out"
    assert sweeps.main([str(path), "--output", str(output), "--workers", "1", "--record", "2",
                        "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("metrics equal the in-process run") == 2
    recorded = json.loads((output / "recorded.json").read_text())
    assert [entry["point"] for entry in recorded] == [0, 2]  # the first and the last
    for entry in recorded:
        assert entry["differences"] == []
        run = load_run(entry["bag"])
        assert len(run.state_time_ns) == sweeps.Sweep.from_dict(GRID).experiment_for(
            sweeps.Sweep.from_dict(GRID).points()[0]).steps


def test_a_row_that_differs_from_its_graph_run_is_named(tmp_path):
    sweep = sweeps.Sweep.from_dict(GRID)
    table = sweeps.run_sweep(sweep, tmp_path, show_progress=False)
    table.rows[0]["tracking.rms_m"] = repr(float(table.rows[0]["tracking.rms_m"]) * (1 + 1e-15))
    (entry,) = sweeps.record_points(sweep, table, 1, tmp_path, show_progress=False)
    assert entry.differences == ["tracking.rms_m"]
