"""The whole workflow as one command through the real graph, then each step's command on
its files: excite (1 ms, 4 s, recorded to a bag), identify, synthesise, reduce, lower."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiment_runner.design.cli import (
    design_smc_main,
    frequency_response_main,
    identify_main,
    reduce_main,
)
from experiment_runner.design.files import read_experiment_file
from experiment_runner.design.reduction import closed_form_gains, reduce_smc_to_pdf
from platform_sim.model.parameters import PlatformParameters
from servo_controller.laws.smc import SmcParameters

pytestmark = pytest.mark.graph
COMMANDS = Path(sys.executable).parent


@pytest.fixture(scope="module")
def chain(tmp_path_factory) -> Path:
    output = tmp_path_factory.mktemp("chain")
    env = dict(os.environ)  # the runner finds the nodes as ros2 run does: this venv's prefix
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, env.get("AMENT_PREFIX_PATH", "")])
    done = subprocess.run([str(COMMANDS / "servo-design-chain"), "--output", str(output)],
                          capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "== summary" in done.stdout
    return output


def test_the_chain_identifies_the_realistic_plant_and_finds_its_yaw_mode(chain):
    summary = json.loads((chain / "summary.json").read_text())
    estimates = summary["identification"]
    for name in ("mass_kg", "k_e"):
        assert estimates[name]["value"] == pytest.approx(estimates[name]["true"], rel=0.02)
    (found,), (model,) = summary["resonances_hz"]["yaw"], summary["model_resonances_hz"]["yaw"]
    assert found == pytest.approx(model, rel=0.02)
    assert (chain / "figures" / "plant_frequency_response.png").stat().st_size > 10_000
    assert (chain / "figures" / "gain_lowering.png").stat().st_size > 10_000


def test_the_reduction_is_within_1_percent_of_the_closed_form_on_the_true_parameters(chain):
    smc = read_experiment_file(chain / "smc.yaml").controller_config()
    reduction = reduce_smc_to_pdf(smc)
    true_pk1v, true_pk2v = closed_form_gains(SmcParameters(design_model=PlatformParameters()))
    np.testing.assert_allclose(reduction.pk1v, true_pk1v, rtol=0.01)
    np.testing.assert_allclose(reduction.pk2v, true_pk2v, rtol=0.01)


def test_the_written_files_are_experiments_the_runner_accepts(chain):
    for name, controller in (("params.yaml", "smc"), ("smc.yaml", "smc"), ("pdf.yaml", "pdf")):
        assert read_experiment_file(chain / name).controller == controller
    pdf = read_experiment_file(chain / "pdf.yaml").controller_config()
    summary = json.loads((chain / "summary.json").read_text())
    assert pdf.pk1v == pytest.approx(np.mean(summary["reduction"]["pk1v"])
                                     / summary["chosen_factor"])
    assert pdf.feedback_source == "scales"


def test_each_step_runs_as_its_own_command_on_the_bag_and_the_files(chain, tmp_path):
    bag = chain / "bags" / "identification"
    assert identify_main([str(bag), "--output", str(tmp_path / "params.yaml")]) == 0
    again = json.loads((tmp_path / "params.identification.json").read_text())
    first = json.loads((chain / "params.identification.json").read_text())
    assert again["estimates"] == first["estimates"]  # the same bag, the same numbers
    assert design_smc_main([str(tmp_path / "params.yaml"), "--poles", "-11", "-100", "--k",
                            "40", "40", "--phi", "0.112", "0.1", "--output",
                            str(tmp_path / "smc.yaml")]) == 0
    assert reduce_main([str(tmp_path / "smc.yaml"), "--plant", str(bag), "--factor", "8.625",
                        "--factors", "1", "8.625", "--output", str(tmp_path / "pdf.yaml")]) == 0
    pdf = read_experiment_file(tmp_path / "pdf.yaml").controller_config()
    assert pdf.pk1v == pytest.approx(1600.0, rel=0.01)
    assert pdf.pk2v == pytest.approx(-149.56, rel=0.01)
    assert frequency_response_main([str(tmp_path / "pdf.yaml"), "--loop", "velocity",
                                    "--in-process", "--f0", "1", "--f1", "50", "--duration",
                                    "3", "--output", str(tmp_path / "sweeps")]) == 0
    assert (tmp_path / "sweeps" / "closed_loop_response.png").is_file()


def test_a_bad_input_exits_with_2(tmp_path):
    assert design_smc_main([str(tmp_path / "missing.yaml"), "--output",
                            str(tmp_path / "smc.yaml")]) == 2
