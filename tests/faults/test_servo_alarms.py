"""FANUC-style servo alarms stop the motion, appear on /diagnostics and in the bag; two
experiments at once on one machine never see each other."""
import pytest
from faults_support import start_runner

from experiment_runner.bag.reader import load_run

pytestmark = pytest.mark.graph

SHORT_CYCLIC = ("plant.fidelity=analytical", "trajectory.cycles=1",
                "trajectory.cycle_period_s=0.5")


def alarm_run(tmp_path, *settings):
    runner = start_runner(tmp_path / "out", *SHORT_CYCLIC, *settings)
    _, err = runner.communicate(timeout=120)
    run = load_run(tmp_path / "out" / "bags" / "fault")
    errors = [d for d in run.diagnostics if d.level == 2]
    return runner.returncode, err, errors


def test_excess_following_error_stops_the_motion(tmp_path):
    # The I-P loop lags a 30 mm move by about |PK2V| v / PK1V = 11 mm: far beyond 1 mm.
    code, err, errors = alarm_run(tmp_path, "controller_parameters.following_error_limit_m=0.001")
    assert code == 1 and "excess following error" in err
    assert any("excess following error" in e.message for e in errors)


def test_force_saturation_held_too_long_disables_the_drives(tmp_path):
    # A 10 mm step at the paper's high gains asks 13800 N/m x 10 mm = 138 N of a 30 N drive.
    code, err, errors = alarm_run(tmp_path, "plant.drive.force_limit_n=30",
                                  "trajectory.profile=step", "trajectory.amplitude_m=0.01",
                                  "controller_parameters.pk1v=13800",
                                  "controller_parameters.pk2v=-1290",
                                  "plant.loop.saturation_alarm_s=0.005")  # held 9 ms
    assert code == 1 and "force saturation" in err
    assert any("force saturation" in e.message for e in errors)


def test_two_experiments_at_once_do_not_see_each_other(tmp_path):
    runners = [start_runner(tmp_path / f"run{i}", "plant.fidelity=analytical",
                            "trajectory.profile=step", f"trajectory.amplitude_m={a}",
                            "trajectory.settle_s=0.5")
               for i, a in enumerate((0.001, 0.004))]
    for r in runners:
        r.communicate(timeout=120)
        assert r.returncode == 0
    for i, amplitude in enumerate((0.001, 0.004)):
        run = load_run(tmp_path / f"run{i}" / "bags" / "fault")
        assert run.reference.position[-1, 0] == amplitude
        assert run.configuration["experiment"]["trajectory"]["amplitude_m"] == amplitude
        assert abs(run.position[-1, 0] - amplitude) < 1e-4  # it followed its own reference
