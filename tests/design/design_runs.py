"""In-process excitation runs shared by the design tests (each computed once per session)."""
import dataclasses
from functools import cache

from experiment_runner.bag.reader import RunRecord
from experiment_runner.design.excitation import DEFAULT_EXCITATION, excitation_experiment
from experiment_runner.design.identify import RunData, geometry_only, run_data
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process
from platform_sim.config import LoopConfig, PlantConfig


def plant(fidelity: str, period_s: float = 1e-3) -> PlantConfig:
    return PlantConfig(fidelity=fidelity, loop=LoopConfig(period_s=period_s))


@cache
def excitation_record(fidelity: str, period_s: float = 1e-3,
                      f1_hz: float = DEFAULT_EXCITATION.f1_hz) -> tuple[Experiment, RunRecord]:
    """The default identification experiment on a plant, run in-process."""
    excitation = dataclasses.replace(DEFAULT_EXCITATION, f1_hz=f1_hz,
                                     multisine_lines=round(2 * f1_hz))
    experiment = excitation_experiment(f"ident_{fidelity}", plant(fidelity, period_s),
                                       excitation)
    return experiment, run_in_process(experiment)


@cache
def excitation_run(fidelity: str, period_s: float = 1e-3,
                   f1_hz: float = DEFAULT_EXCITATION.f1_hz) -> tuple[Experiment, RunData]:
    experiment, record = excitation_record(fidelity, period_s, f1_hz)
    return experiment, run_data(record)


def geometry(experiment: Experiment):
    return geometry_only(experiment.plant.platform)
