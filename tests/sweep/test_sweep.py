"""run-sweep in-process: the points drawn, one row per point whatever the pool, failures as rows,
resuming, and the refusals."""
import csv
import json

import numpy as np
import pytest
import yaml
from sweep_cases import DELAY, EXPERIMENT, tiny_sweep

from experiment_runner import sweep as sweeps
from experiment_runner.analyse_cli import summarise
from experiment_runner.inprocess import run_in_process


def test_points_cross_the_grid_with_the_samples_and_depend_only_on_their_index():
    sweep = tiny_sweep()
    points = sweep.points()
    assert len(points) == sweep.size == 12 and [p.index for p in points] == list(range(12))
    grid = {(p.settings["controller_parameters.pk1v"], p.settings[DELAY]) for p in points}
    assert len(grid) == 6
    payloads = [p.settings["plant.platform.payload_mass_kg"] for p in points]
    assert all(0.0 <= m <= 5.0 for m in payloads) and payloads[0:2] == payloads[2:4]
    assert len({p.seed for p in points}) == 12  # a seed of its own for every point
    again = tiny_sweep().points()
    assert again == points
    other = tiny_sweep(random={"samples": 2, "seed": 8,
                               "uniform": {"plant.platform.payload_mass_kg": [0.0, 5.0]}})
    assert other.points()[0].settings != points[0].settings
    assert sweep.experiment_for(points[5]).plant.disturbances.seed == points[5].seed


def test_latin_hypercube_puts_one_sample_in_every_stratum():
    sweep = sweeps.Sweep.from_dict({"experiment": EXPERIMENT, "random": {
        "samples": 50, "seed": 3, "latin_hypercube": {
            "plant.platform.mu_s": [0.001, 0.011], "plant.platform.payload_mass_kg": [0, 5]}}})
    points = sweep.points()
    mu = np.array([p.settings["plant.platform.mu_s"] for p in points])
    payload = np.array([p.settings["plant.platform.payload_mass_kg"] for p in points])
    for values, low, high in ((mu, 0.001, 0.011), (payload, 0.0, 5.0)):
        strata = np.floor((values - low) / (high - low) * 50).astype(int)
        assert sorted(strata) == list(range(50))


@pytest.mark.parametrize("changes,culprit", [
    ({"grid": {"plant.platform.no_such": [1]}}, "grid.plant.platform.no_such"),
    ({"grid": {"controller_parameters.pk1v": []}}, "grid.controller_parameters.pk1v"),
    ({"grid": {}, "random": {"samples": 3, "uniform": {"plant.platform.mu_s": [0.1, 0.01]}}},
     "random.uniform.plant.platform.mu_s"),
    ({"random": {"samples": 3, "uniform": {}, "latin_hypercube": {}}}, "not both"),
    ({"random": {"samples": 0, "uniform": {"plant.platform.mu_s": [0.01, 0.02]}}},
     "random.samples"),
    ({"gird": {}}, "gird"),
    ({"experiment": {**EXPERIMENT, "controller": "nope"}}, "nope"),
    ({"seed_key": "plant.nothing"}, "seed_key.plant.nothing"),
])
def test_a_bad_sweep_is_refused_naming_its_key(changes, culprit):
    with pytest.raises(ValueError, match=culprit.replace(".", r"\.")):
        tiny_sweep(**changes)


def test_pool_of_two_gives_the_table_of_one_process_and_failed_points_are_rows(tmp_path):
    sweep = tiny_sweep()
    one = sweeps.run_sweep(sweep, tmp_path / "one", workers=1, show_progress=False)
    two = sweeps.run_sweep(sweep, tmp_path / "two", workers=2, show_progress=False)
    text = (tmp_path / "one" / "sweep.csv").read_text()
    assert text == (tmp_path / "two" / "sweep.csv").read_text()
    rows = sweeps.load_table(tmp_path / "one" / "sweep.csv")
    assert [int(r["point"]) for r in rows] == list(range(12))
    assert one.rows.keys() == two.rows.keys()
    header = next(csv.reader(text.splitlines()))
    assert header[:5] == ["point", "controller_parameters.pk1v", DELAY,
                          "plant.platform.payload_mass_kg", "seed"]
    failed = [r for r in rows if r["status"] != "ok"]
    assert {float(r[DELAY]) for r in failed} == {0.0025} and len(failed) == 6
    assert all("computation_delay_s" in r["status"] and "\n" not in r["status"] for r in failed)
    # an ok row holds exactly the numeric metrics of analyse-bag's summary of that point
    point = sweep.points()[4]
    expected = sweeps.numeric_metrics(summarise(run_in_process(sweep.experiment_for(point))))
    row = rows[4]
    assert row["status"] == "ok" and expected
    assert {name: row[name] for name in expected} == {
        name: sweeps.cell(value) for name, value in expected.items()}
    assert float(row["travel.settling_time_s"]) > 0


def test_resume_runs_only_the_missing_points_and_refuses_another_sweep(tmp_path):
    sweep = tiny_sweep()
    table = sweeps.run_sweep(sweep, tmp_path, show_progress=False)
    complete = (tmp_path / "sweep.csv").read_text()
    lines = complete.splitlines(keepends=True)
    (tmp_path / "sweep.csv").write_text("".join(lines[:5]))  # header and points 0-3

    ran = []

    def counting(s, points):
        ran.extend(p.index for p in points)
        return sweeps.run_local(s, points, 1)

    with pytest.raises(ValueError, match="--resume"):
        sweeps.run_sweep(sweep, tmp_path, show_progress=False)
    sweeps.run_sweep(sweep, tmp_path, resume=True, show_progress=False, runner=counting)
    assert ran == list(range(4, 12))
    assert (tmp_path / "sweep.csv").read_text() == complete
    assert len(table.rows) == 12
    other = tiny_sweep(grid={"controller_parameters.pk1v": [900.0]})
    with pytest.raises(ValueError, match="a different sweep"):
        sweeps.run_sweep(other, tmp_path, resume=True, show_progress=False)
    assert (tmp_path / "sweep.csv").read_text() == complete  # nothing lost


def test_command_line_runs_a_sweep_file_and_refuses_a_bad_one(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"experiment": EXPERIMENT,
                                    "grid": {"controller_parameters.pk1v": [1200.0, 1600.0]}}))
    assert sweeps.main([str(path), "--output", str(tmp_path / "out"), "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert "2 points (0 failed)" in captured.out and "done" in captured.err
    manifest = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert manifest["points"] == 2
    path.write_text(yaml.safe_dump({"experiment": EXPERIMENT, "grid": {"trajectory.nope": [1]}}))
    assert sweeps.main([str(path), "--output", str(tmp_path / "bad")]) == 2
    assert "grid.trajectory.nope: not a setting" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_a_point_whose_servo_alarm_latched_says_so_and_is_never_recorded(tmp_path):
    """The graph's runner ends a run at its first alarm; in-process the run goes on without
    force, so such a point is no ``ok`` (its metrics kept) and ``--record`` never picks it."""
    limit = "controller_parameters.following_error_limit_m"
    sweep = sweeps.Sweep.from_dict({"experiment": EXPERIMENT,
                                    "grid": {limit: [0.0, 1e-4]}})  # the 5 mm step lags 0.1 mm
    table = sweeps.run_sweep(sweep, tmp_path, workers=1, show_progress=False)
    free, stopped = sweeps.load_table(tmp_path / "sweep.csv")
    assert free["status"] == "ok"
    assert stopped["status"].startswith("alarm: excess following error: ")
    assert " at t = " in stopped["status"] and "\n" not in stopped["status"]
    # the metrics kept are the stopped machine's: it never left home, the free one did
    step = EXPERIMENT["trajectory"]["amplitude_m"]
    assert abs(float(stopped["tracking.steady_state_error_m"])) > 0.99 * step
    assert abs(float(free["tracking.steady_state_error_m"])) < 0.1 * step
    assert sweeps.chosen_points(table, 2) == [0]
