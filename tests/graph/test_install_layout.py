"""Every executable is installed the ament_python way and runs when resolved as ros2 run does."""
import os
import subprocess
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from experiment_runner.processes import graph_environment

EXECUTABLES = {"platform_sim": ["plant"], "servo_controller": ["smc", "pdf"],
               "experiment_runner": ["runner", "analyse", "player", "repair", "identify_plant",
                                     "design_smc", "reduce_to_pdf", "frequency_response",
                                     "servo_design_chain", "sweep", "foxglove_bridge"]}


@pytest.mark.parametrize("package", sorted(EXECUTABLES))
def test_package_is_in_the_ament_index_with_its_manifest(package):
    share = Path(get_package_share_directory(package))
    assert (share / "package.xml").read_text().count(f"<name>{package}</name>") == 1
    marker = Path(get_package_prefix(package)) / "share/ament_index/resource_index/packages"
    assert (marker / package).is_file()


def bad_invocation(package: str, executable: str, tmp_path: Path) -> tuple[list[str], str]:
    """Arguments that must make the executable fail at once, and what its error must name."""
    if package == "platform_sim":
        return ["--ros-args", "-p", "loop.period_s:=-1.0"], "period_s"
    if package == "servo_controller":
        return ["--ros-args", "-p", "stale_state_timeout_s:=-1.0"], "stale_state_timeout_s"
    if executable == "runner":
        return ["--controller", "nonexistent"], "nonexistent"
    if executable == "foxglove_bridge":
        return ["--backlog", "0"], "backlog"
    if executable in ("analyse", "player", "repair"):
        return [str(tmp_path / "no_such_bag")], "no_such_bag"
    return [str(tmp_path / "no_such_file")], "required: --output"  # the design tools


@pytest.mark.parametrize("package,executable",
                         [(p, e) for p, exes in sorted(EXECUTABLES.items()) for e in exes])
def test_executable_resolves_like_ros2_run_and_starts(package, executable, tmp_path):
    path = Path(get_package_prefix(package)) / "lib" / package / executable
    assert path.is_file() and os.access(path, os.X_OK)
    # Invalid input must end it at once with one line naming the culprit: this proves the
    # wrapper starts the right module with the venv's Python, without a running graph.
    env = graph_environment(99)
    env["PYTHONPATH"] = "/nonexistent/python3.12/site-packages"  # a sourced ROS 2 must not leak
    args, culprit = bad_invocation(package, executable, tmp_path)
    done = subprocess.run([str(path), *args], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode in (1, 2), done.stderr
    errors = [line for line in done.stderr.splitlines() if culprit in line]
    assert len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "Warning" not in done.stderr, done.stderr  # e.g. runpy's double import


def test_launch_file_is_installed():
    share = Path(get_package_share_directory("experiment_runner"))
    source = (share / "launch" / "graph.launch.py").read_text()
    assert "generate_launch_description" in source
