"""The short version of `make soak` (issue 27, item 4): a few seconds of simulated time under
seeded faults, every bag checked by the soak itself; here its verdict and summary are checked."""
import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.graph


def test_a_short_soak_under_faults_loses_no_step(tmp_path):
    output = tmp_path / "soak"
    run = subprocess.run([sys.executable, "-m", "experiment_runner.soak", "--output", str(output),
                          "--sim-seconds", "6", "--segment-sim-s", "3",
                          "--mean-fault-interval-s", "0.6", "--seed", "3"],
                         capture_output=True, text=True, timeout=600)
    summary = json.loads((output / "summary.json").read_text())
    assert run.returncode == 0, (summary["problems"], run.stderr[-2000:])
    assert summary["problems"] == [] and summary["steps_lost"] == 0
    assert summary["simulated_s"] >= 6
    assert summary["faults"] >= 5 and len(summary["faults_by_kind"]) >= 3
    assert sum(summary["faults_by_kind"].values()) == summary["faults"]
    bags = sorted((output / "bags").iterdir())
    assert [b.name for b in bags] == [r["segment"] for r in summary["segment_results"]]
    assert sum(r["steps"] for r in summary["segment_results"]) >= 6000
