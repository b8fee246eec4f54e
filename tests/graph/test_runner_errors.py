"""Bad input to the runner: one line saying what and where, a non-zero exit, nothing left over."""
import os
import subprocess
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from experiment_runner.testing import pids_mentioning

RUNNER = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner/runner"


def run_runner(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RUNNER), "--quiet", "--output", str(cwd / "out"), *args],
                          env=dict(os.environ), capture_output=True, text=True, timeout=120,
                          cwd=cwd)


def one_line_error(done: subprocess.CompletedProcess) -> str:
    lines = [line for line in done.stderr.splitlines() if line.startswith("experiment-runner:")]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    return lines[0]


@pytest.mark.parametrize("content,expected", [
    (None, "cannot read"),
    ("name: [unclosed", "not valid YAML"),
    ("name: x\ncontroller: lqr\n", "unknown controller 'lqr'"),
    ("name: x\nplant: {drive: {force_limit_n: -5}}\n", "plant.drive.force_limit_n"),
    ("name: x\nplant: {drive: {forse_limit_n: 5}}\n", "forse_limit_n: unknown parameter"),
    ("name: x\ncontroller_parameters: {pk1v: .nan}\n", "controller_parameters.pk1v"),
    ("name: x\ntrajectory: {amplitude_m: 0.08}\n", "beyond the travel limit"),
])
def test_invalid_experiment_is_refused_before_anything_starts(tmp_path, content, expected):
    path = tmp_path / "experiment.yaml"
    if content is not None:
        path.write_text(content)
    done = run_runner("--experiment", str(path), cwd=tmp_path)
    assert done.returncode == 2
    assert expected in one_line_error(done)
    assert not (tmp_path / "out").exists()  # nothing was started or written


@pytest.mark.graph
@pytest.mark.parametrize("executable,expected", [
    ("no_such_controller", "no executable 'no_such_controller' in package 'servo_controller'"),
    ("../../bin/python3", "controller exited with code"),  # not a node: it exits at once
])
def test_a_controller_that_cannot_run_ends_the_run_cleanly(tmp_path, executable, expected):
    done = run_runner("--controller", "external", "--name", "ext",
                      "--set", "external_package=servo_controller",
                      "--set", f"external_executable={executable}",
                      "--set", "plant.fidelity=analytical", cwd=tmp_path)
    assert done.returncode == 1
    assert expected in one_line_error(done)
    assert pids_mentioning(str(tmp_path)) == []
