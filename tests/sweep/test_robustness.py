"""The report's robustness study at a tiny size: the sweeps it runs, its figures and section."""
import pytest

from experiment_runner.analysis import robustness
from experiment_runner.sweep import OK, load_table
from platform_sim.config import PlantConfig
from platform_sim.parameter_spec import build_dataclass

TINY = robustness.StudySize(monte_carlo_points=3, k1_values=2, phi1_values=2, record_s=0.6)


def test_both_controllers_meet_the_same_plants_and_the_map_covers_its_grid():
    sweeps = robustness.study_sweeps(TINY)
    smc, pdf = (sweeps[name].points() for name in robustness.MONTE_CARLO)
    assert [p.settings for p in smc] == [p.settings for p in pdf] and len(smc) == 3
    ranges = robustness.uncertain_plant(1e-3)
    for point in smc:
        for key, (low, high) in ranges.items():
            assert low <= point.settings[key] <= high, key
    assert sweeps["smc"].experiment["controller"] == "smc"
    assert sweeps["pdf"].experiment["controller"] == "pdf"
    k1_map = sweeps[robustness.K1_MAP].points()
    assert {(p.settings["controller_parameters.k1"], p.settings["controller_parameters.phi1"])
            for p in k1_map} == {(16.0, 0.04), (16.0, 0.24), (96.0, 0.04), (96.0, 0.24)}


def test_the_delay_axis_spans_all_the_machine_emulates():
    """From no delay to the longest the machine takes: a hair longer is refused."""
    period = PlantConfig().loop.period_s  # the machines below run at it
    low, high = robustness.uncertain_plant(period)["plant.drive.computation_delay_s"]
    for delay in (low, high):
        build_dataclass(PlantConfig, {"drive.computation_delay_s": delay}).build_machine()
    with pytest.raises(ValueError, match="computation_delay_s"):
        build_dataclass(PlantConfig, {"drive.computation_delay_s": high * (1 + 1e-9)}
                        ).build_machine()
    assert low == 0.0


def test_the_study_writes_its_tables_and_the_report_section_draws_from_them(tmp_path):
    tables = robustness.run_study(tmp_path, TINY, workers=1, show_progress=False)
    assert sorted(tables) == sorted([*robustness.MONTE_CARLO, robustness.K1_MAP])
    for name, path in tables.items():
        rows = load_table(path)
        assert len(rows) == robustness.study_sweeps(TINY)[name].size
        assert all(row["status"] == OK for row in rows), [row["status"] for row in rows]
    section = "\n".join(robustness.report_section(tmp_path))
    for figure in ("robustness_monte_carlo.png", "robustness_sensitivity.png",
                   "robustness_k1_map.png"):
        assert f"(figures/{figure})" in section
        assert (tmp_path / "figures" / figure).stat().st_size > 20_000
    assert "| settling time, 2 % band (s) |" in section and "3, none failed" in section
    assert robustness.report_section(tmp_path / "nothing") == []
