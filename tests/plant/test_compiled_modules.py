"""The compiled per-period modules: compiled, safe at their boundary, and the Python they are.

The modules of one control period (``hatch_build.COMPILED``) are plain Python typed for Cython;
the install compiles them. Compiled, they index typed memory, so a wrong array must be refused
(ValueError or IndexError naming the fault), never a crash or a read past an array's end; and
they must compute exactly what their source computes when it runs uncompiled.
"""
import ast
import importlib
import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process
from platform_sim.machine import Measure, round_half_even
from platform_sim.model.integrator import CommonPeriod, apply_map
from servo_controller.laws.pdf import PdfParameters, PdfServo

ROOT = Path(__file__).resolve().parents[2]


def compiled_modules() -> list[str]:
    """hatch_build.COMPILED, read without importing the build hook (hatchling is a build
    dependency only)."""
    tree = ast.parse((ROOT / "hatch_build.py").read_text())
    value = next(node.value for node in tree.body if isinstance(node, ast.Assign)
                 and node.targets[0].id == "COMPILED")
    return [item.value.removesuffix(".py").replace("/", ".") for item in value.elts]


def test_every_period_module_is_compiled():
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    for name in compiled_modules():
        assert importlib.import_module(name).__file__.endswith(suffix), name


def test_a_map_is_applied_row_by_row_in_column_order():
    rng = np.random.default_rng(7)
    matrix, w = rng.normal(size=(37, 25)) * 10.0 ** rng.integers(-8, 8, (37, 25)), rng.normal(
        size=25)
    out = np.empty(37)
    apply_map(matrix, w, out)
    in_order = [float(sum((a * b for a, b in zip(row.tolist(), w.tolist(), strict=True)), 0.0))
                for row in matrix]
    assert out.tolist() == in_order


def test_the_scales_round_as_c_does_signed_zeros_and_halves_included():
    """``round_half_even`` is nearbyint in the default rounding mode (numpy's rint), to the
    bit: a measurement of -0.3 quanta is -0.0, as it was when the rounding was C's."""
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.normal(size=20000) * 10.0 ** rng.integers(-3, 9, 20000),
                             np.arange(-6.0, 6.5, 0.5), [-0.0, 0.0, -0.3, 0.3, 2.0**53 + 1.0,
                                                         -1e300, 1e300, np.inf, -np.inf]])
    rounded = np.array([round_half_even(x) for x in values.tolist()])
    assert rounded.tobytes() == np.rint(values).tobytes()


def test_wrong_arrays_are_refused():
    matrix, w, out = np.ones((3, 4)), np.ones(4), np.empty(3)
    with pytest.raises(ValueError, match="do not fit"):
        apply_map(matrix, w, np.empty(2))
    with pytest.raises(ValueError, match="dtype mismatch"):
        apply_map(matrix, w.astype(np.float32), out)
    with pytest.raises(ValueError, match="contiguous"):
        apply_map(np.ones((4, 3)).T, w, out)
    read_only = np.empty(3)
    read_only.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        apply_map(matrix, w, read_only)
    with pytest.raises(ValueError, match="dtype mismatch|byte order|endian"):
        apply_map(matrix, w.astype(">f8"), out)
    maps, work, no_signs = np.ones((1, 3, 4)), np.ones(4), np.zeros(0, dtype=bool)
    for first, n, series_width in ((-7, 1, 1), (0, -1, 1), (3, 1, 1)):  # outside the arrays
        with pytest.raises(ValueError, match="the period's maps, work vector"):
            CommonPeriod(maps, np.ones(1, dtype=bool), work, first, n, False, no_signs,
                         no_signs, series_width, np.empty(series_width - n))
    with pytest.raises(ValueError, match="the period's maps, work vector"):  # no piece
        CommonPeriod(np.ones((0, 3, 4)), np.ones(0, dtype=bool), work, 2, 1, False, no_signs,
                     no_signs, 2, np.empty(1))
    with pytest.raises(ValueError, match="the output matrix"):
        Measure(np.zeros((3, 4)), 1.0, 1e-9)
    law = PdfServo(PdfParameters(), PdfParameters().design_model, 1e-3).law
    measured = np.zeros(8)
    with pytest.raises(IndexError, match="Out of bounds"):  # a reference of five values
        law.step(measured, measured, np.zeros(5), np.zeros(2), np.empty(2))
    with pytest.raises(ValueError, match="feedback_values"):
        law.step(np.zeros(3), np.zeros(3), np.zeros(6), np.zeros(2), np.empty(2))


# The pure-Python twin: the compiled modules' sources imported in their place.
UNCOMPILED_RUN = """
import importlib.util, json, sys
import numpy as np

names = set(json.loads(sys.argv[1]))


class Uncompiled:
    def find_spec(self, name, path=None, target=None):
        if name not in names:
            return None
        source = sys.argv[2] + "/" + name.replace(".", "/") + ".py"
        return importlib.util.spec_from_file_location(name, source)


sys.meta_path.insert(0, Uncompiled())
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process

for name in names:
    assert sys.modules[name].__file__.endswith(".py"), name
record = run_in_process(Experiment.from_dict(json.loads(sys.argv[3])))
np.savez(sys.argv[4], **{key: getattr(record, key) for key in json.loads(sys.argv[5])})
"""

RECORDED = ("state_time_ns", "position", "velocity", "applied_force_n", "command_force_n")

SHORT_RUNS = {  # both laws, both models, the scales, the filters, a delay and stick-slip
    "pdf": {"name": "twin", "controller": "pdf",
            "plant": {"fidelity": "high_fidelity", "drive": {"computation_delay_s": 1.5e-3}},
            "controller_parameters": {"feedback_source": "scales", "torque_filter_hz": 300.0,
                                      "notch_frequency_hz": 250.0,
                                      "position_gain_per_s": 30.0},
            "trajectory": {"profile": "step", "amplitude_m": 0.001, "start_s": 0.01,
                           "settle_s": 0.09}},
    "smc": {"name": "twin", "controller": "smc", "plant": {"fidelity": "analytical"},
            "trajectory": {"profile": "step", "amplitude_m": 0.001, "start_s": 0.01,
                           "settle_s": 0.09}},
}


@pytest.mark.parametrize("law", SHORT_RUNS)
def test_the_uncompiled_sources_give_the_compiled_record_to_the_bit(law, tmp_path):
    experiment = Experiment.from_dict(SHORT_RUNS[law])
    compiled = run_in_process(experiment)
    out = tmp_path / "uncompiled.npz"
    subprocess.run([sys.executable, "-c", UNCOMPILED_RUN, json.dumps(compiled_modules()),
                    str(ROOT), json.dumps(SHORT_RUNS[law]), str(out), json.dumps(RECORDED)],
                   check=True, timeout=600)
    uncompiled = np.load(out)
    for name in RECORDED:  # bytes: signed zeros too
        assert uncompiled[name].tobytes() == getattr(compiled, name).tobytes(), name
