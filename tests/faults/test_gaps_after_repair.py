"""The issue-27 hole: repair-bag drops a damaged chunk of a runner's bag, and the steps it held
are then reported, by their stamps, by repair-bag, analyse-bag (stderr and --json), the
player (a warning as it starts) and the bag's step report, none silent."""
import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from experiment_runner.bag.gaps import step_report
from experiment_runner.bag.reader import load_run
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import start_node
from platform_sim import contract

pytestmark = pytest.mark.graph


def tool(module: str, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_a_repaired_bag_reports_the_steps_it_lacks(tmp_path, ros_graph):
    experiment = Experiment.from_dict({
        "name": "holed", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 2, "dwell_s": 0.05, "settle_s": 0.2}})
    result = run_experiment(experiment, tmp_path / "holed",
                            options=RunOptions(show_progress=False))
    steps = result.steps
    assert steps == experiment.steps
    (path,) = result.bag.glob("*.mcap")
    with open(path, "rb") as stream:
        indexes = sorted(make_reader(stream).get_summary().chunk_indexes,
                         key=lambda index: index.message_start_time)
    middle = indexes[len(indexes) // 2]
    with open(path, "r+b") as stream:  # bytes overwritten in the chunk's compressed data
        stream.seek(middle.chunk_start_offset + middle.chunk_length // 2)
        stream.write(b"\xde\xad\xbe\xef" * 8)
    repaired = tool("experiment_runner.bag.repair", result.bag)
    assert repaired.returncode == 0, repaired.stderr
    states = load_run(result.bag).state_time_ns // 1_000_000
    lost = np.setdiff1d(np.arange(steps), states)
    assert lost.size >= 50 and np.array_equal(lost, np.arange(lost[0], lost[-1] + 1))
    first, last = int(lost[0]), int(lost[-1])
    line = (f"{contract.STATE_TOPIC}: {lost.size} steps missing, {first / 1e3:.3f}-"
            f"{last / 1e3:.3f} s (steps {first}-{last})")
    assert line in repaired.stdout, repaired.stdout

    report = step_report(result.bag)
    assert report.mode == "lockstep" and report.expected_steps == steps
    assert report.missing == lost.size
    assert {g.topic for g in report.gaps} == {contract.CLOCK_TOPIC, contract.STATE_TOPIC,
                                              contract.COMMAND_TOPIC}

    analysed = tool("experiment_runner.analyse_cli", result.bag, "--json")
    assert analysed.returncode == 0, analysed.stderr
    out = json.loads(analysed.stdout)
    assert out["state_samples"] == steps - lost.size
    state_gaps = [g for g in out["gaps"] if g["topic"] == contract.STATE_TOPIC]
    assert [(g["first_step"], g["last_step"], g["count"]) for g in state_gaps] == [
        (first, last, lost.size)]
    assert out["metrics_over_gaps"]["record"] == lost.size
    assert f"analyse-bag: warning: missing steps: {line}" in analysed.stderr.splitlines()
    assert "the metrics are computed over" in analysed.stderr

    player = start_node("player", "experiment_runner", "player", ros_graph.env,
                        ros_graph.work_dir / "logs",
                        extra_args=[str(result.bag), "--rate", "20", "--delay", "0"])
    ros_graph.processes.append(player)  # stopped by PID with the harness
    ros_graph.wait_for(lambda: player.exit_code() is not None, 60, "the player to finish")
    assert player.exit_code() == 0, player.log_tail()
    assert f"replayed without them: {line}" in player.log_path.read_text()
