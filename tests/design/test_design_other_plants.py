"""The design chain on plants unlike ours: each drawn here from the defaults by random factors
(lighter and heavier, softer and stiffer bearings, other block and motor layouts, payloads,
both fidelities), excited with the hold the chain picks for it and identified within 2 %; and
a plant on which the default hold grows, which the checks refuse before and after the run."""
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import optimize

from experiment_runner.design.cli import (
    ChainStopped,
    chain_main,
    design_chain,
    frequency_response_main,
    identify_run,
    reduce_main,
)
from experiment_runner.design.excitation import (
    DEFAULT_EXCITATION,
    check_excitation,
    check_excitation_run,
    check_hold,
    excitation_experiment,
    run_length_s,
    stabilising_hold,
    stabilising_loop,
)
from experiment_runner.design.files import read_experiment_file, write_experiment_file
from experiment_runner.design.identify import run_data
from experiment_runner.design.reduction import (
    CRITICAL_SEARCH_MAX_FACTOR,
    CRITICAL_SEARCH_POINTS,
    assess,
    critical_damping_factor,
    unlowered_pdf,
    with_period,
)
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process
from experiment_runner.trajectories import TrajectorySpec
from platform_sim.config import PlantConfig
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from servo_controller.laws.smc import SmcParameters

OURS = PlatformParameters()
SEED = 20261217


@dataclasses.dataclass(frozen=True)
class Draw:
    """Ranges (low, high) of the factors on our plant's values; the payload in kg."""

    size: tuple[float, float] = (1.0, 1.0)  # plate lengths: mass ~ size^2, Iz ~ size^4
    stiffness: tuple[float, float] = (1.0, 1.0)  # lateral and vertical, every block
    damping: tuple[float, float] = (1.0, 1.0)  # lateral and vertical, every block
    payload_kg: tuple[float, float] = (0.0, 0.0)
    blocks: tuple[float, float] = (1.0, 1.0)  # rail and block half-spans
    block_offsets: tuple[float, float] = (1.0, 1.0)  # xc, yc (negative: the other side)
    motors: tuple[float, float] = (1.0, 1.0)  # d1, d2

    def platform(self, rng: np.random.Generator) -> PlatformParameters:
        def factor(name: str) -> float:
            return float(rng.uniform(*getattr(self, name)))

        size, stiffness, damping, blocks, offsets, motors = (factor(n) for n in (
            "size", "stiffness", "damping", "blocks", "block_offsets", "motors"))
        aspect, skew = float(rng.uniform(0.9, 1.1)), float(rng.uniform(0.8, 1.2))
        return dataclasses.replace(
            OURS, plate_length_x_m=OURS.plate_length_x_m * size,
            plate_length_y_m=OURS.plate_length_y_m * size * aspect,
            payload_mass_kg=float(rng.uniform(*self.payload_kg)),
            lateral_stiffness_n_m=OURS.lateral_stiffness_n_m * stiffness,
            vertical_stiffness_n_m=OURS.vertical_stiffness_n_m * stiffness,
            lateral_damping_n_s_m=OURS.lateral_damping_n_s_m * damping,
            vertical_damping_n_s_m=OURS.vertical_damping_n_s_m * damping,
            block_half_span_x_m=OURS.block_half_span_x_m * blocks,
            block_half_span_y_m=OURS.block_half_span_y_m * blocks * aspect,
            block_centre_offset_x_m=OURS.block_centre_offset_x_m * offsets,
            block_centre_offset_y_m=OURS.block_centre_offset_y_m * offsets * skew,
            d1_m=OURS.d1_m * motors, d2_m=OURS.d2_m * motors * skew)


PLANTS = {
    "light_soft_analytical": ("analytical", Draw(
        size=(0.65, 0.75), stiffness=(0.3, 0.5), payload_kg=(0.3, 1.0), blocks=(0.8, 0.9),
        block_offsets=(-2.0, -1.0), motors=(0.75, 0.85))),
    "heavy_stiff_analytical": ("analytical", Draw(
        size=(1.3, 1.5), stiffness=(2.0, 3.0), payload_kg=(3.0, 6.0), blocks=(1.1, 1.3),
        block_offsets=(1.5, 2.5), motors=(1.2, 1.4))),
    "heavy_stiff_high_fidelity": ("high_fidelity", Draw(
        size=(1.3, 1.5), stiffness=(2.0, 3.0), payload_kg=(3.0, 6.0), blocks=(1.1, 1.3),
        block_offsets=(-2.5, -1.5), motors=(1.2, 1.4))),
    "light_soft_high_fidelity": ("high_fidelity", Draw(
        size=(0.65, 0.75), stiffness=(0.3, 0.5), damping=(0.2, 0.4), payload_kg=(0.3, 1.0),
        blocks=(0.8, 0.9), block_offsets=(1.0, 2.0), motors=(0.75, 0.85))),
    # bearings stiff and hardly damped, motors far apart: the default hold's lag makes the
    # yaw mode grow, and the chain must lower the gains
    "undamped_stiff_high_fidelity": ("high_fidelity", Draw(
        size=(0.95, 1.05), stiffness=(2.2, 2.8), damping=(0.015, 0.025), payload_kg=(0.5, 1.5),
        motors=(1.7, 1.9))),
}
THROUGH_THE_GRAPH = "undamped_stiff_high_fidelity"
"""The plant the graph test runs the chain command on (in-process, only its hold is checked)."""
RNG = np.random.default_rng(SEED)
DRAWN = {name: PlantConfig(fidelity=fidelity, platform=draw.platform(RNG))
         for name, (fidelity, draw) in PLANTS.items()}


def test_the_drawn_plants_are_far_from_ours():
    masses = np.array([plant.platform.mass_kg for plant in DRAWN.values()]) / OURS.mass_kg
    stiffnesses = np.array([plant.platform.k_e for plant in DRAWN.values()]) / OURS.k_e
    assert masses.min() < 0.6 and masses.max() > 2.0
    assert stiffnesses.min() < 0.5 and stiffnesses.max() > 2.0
    assert not any(0.8 < m < 1.25 and 0.8 < k < 1.25
                   for m, k in zip(masses, stiffnesses, strict=True))


@pytest.mark.parametrize("name", [name for name in PLANTS if name != THROUGH_THE_GRAPH])
def test_the_chain_identifies_mass_and_yaw_stiffness_within_2_percent(name, tmp_path):
    plant = DRAWN[name]
    try:
        identification = design_chain(tmp_path, plant, plant.loop.period_s,
                                      in_process=True).identification
    except ChainStopped as stopped:  # the PDF cannot hold an undamped yaw mode (below)
        assert plant.fidelity == "analytical" and "reduction to PDF" in str(stopped)
        assert not (tmp_path / "pdf.yaml").exists()
        identification = stopped.identification
    estimates, truth = identification.identification.estimates, identification.truth
    for parameter in ("mass_kg", "k_e"):
        assert estimates[parameter].value == pytest.approx(truth[parameter], rel=0.02), parameter


def test_the_chain_lowers_the_hold_where_the_default_one_grows():
    plant = DRAWN[THROUGH_THE_GRAPH]
    default = stabilising_loop(plant.loop.period_s)
    run_s = run_length_s(DEFAULT_EXCITATION)
    assert not check_hold(default, plant, run_s).decays
    hold, choice = stabilising_hold(plant)
    assert hold.pk1v < default.pk1v and hold.pk2v / hold.pk1v == pytest.approx(
        default.pk2v / default.pk1v)
    assert check_hold(hold, plant, run_s).decays
    assert "lowered by" in choice
    assert check_excitation(excitation_experiment("lowered", plant, loop=hold)) == []
    assert "does not decay" in " ".join(check_excitation(excitation_experiment("default",
                                                                               plant)))


def experiment_file(path: Path, plant: PlantConfig) -> Path:
    """An experiment file (a PDF on ``plant``), as a user would give the commands."""
    experiment = Experiment(name="user_plant", controller="pdf", plant=plant,
                            trajectory=TrajectorySpec(profile="hold", duration_s=1.0))
    path.write_text(yaml.safe_dump(experiment.to_dict(), sort_keys=False))
    return path


@pytest.mark.graph
def test_the_chain_command_through_the_graph_lowers_the_hold_and_identifies(tmp_path):
    """servo-design-chain --plant on a file holding the drawn plant: the bag's data pass
    the watch and give mass and yaw stiffness within 2 %."""
    plant_file = experiment_file(tmp_path / "plant.yaml", DRAWN[THROUGH_THE_GRAPH])
    env = dict(os.environ)  # the runner finds the nodes as ros2 run does: this venv's prefix
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, env.get("AMENT_PREFIX_PATH", "")])
    output = tmp_path / "chain"
    done = subprocess.run([str(Path(sys.executable).parent / "servo-design-chain"),
                           "--plant", str(plant_file), "--output", str(output)],
                          capture_output=True, text=True, timeout=600, env=env)
    # Its yaw mode is 50 times less damped than ours: the loop at critical damping grows,
    # so the chain stops at the reduction, saying why, with what it identified kept.
    assert done.returncode == 1, done.stderr[-2000:]
    assert "stopped at the reduction to PDF: the loop is unstable" in done.stderr
    assert "lowered by" in done.stdout
    assert (output / "bags" / "identification").is_dir() and (output / "smc.yaml").is_file()
    assert not (output / "pdf.yaml").exists()
    summary = json.loads((output / "summary.json").read_text())
    assert "the smallest stable factor above it is" in summary["stopped"]
    estimates = summary["identification"]
    for parameter in ("mass_kg", "k_e"):
        assert estimates[parameter]["value"] == pytest.approx(estimates[parameter]["true"],
                                                              rel=0.02), parameter


def growing_plant(rng: np.random.Generator) -> PlantConfig:
    """An analytical plant with another mass, inertia and block layout, its bearing stiffness
    set where the default hold's sampled loop grows twenty-fold over the 4 s excitation."""
    platform = Draw(size=(1.05, 1.15), payload_kg=(1.0, 2.0), blocks=(1.1, 1.2),
                    block_offsets=(-2.0, -1.0), motors=(1.1, 1.2)).platform(rng)
    period = PlantConfig().loop.period_s
    target = 20.0 ** (period / DEFAULT_EXCITATION.duration_s)

    def plant(stiffness: float) -> PlantConfig:
        return PlantConfig(fidelity="analytical", platform=dataclasses.replace(
            platform, lateral_stiffness_n_m=platform.lateral_stiffness_n_m * stiffness))

    def excess(stiffness: float) -> float:
        return check_hold(stabilising_loop(period), plant(stiffness), 1.0).spectral_radius - target

    return plant(optimize.brentq(excess, 1.0, 4.0, xtol=1e-6))


def test_the_checks_refuse_a_hold_that_grows_before_and_after_the_run(tmp_path):
    plant = growing_plant(np.random.default_rng(SEED + 1))
    experiment = excitation_experiment("growing", plant)
    hold = check_hold(experiment.controller_config(), plant, run_length_s(DEFAULT_EXCITATION))
    assert 1.0 < hold.spectral_radius < 1.001 and 200.0 < hold.frequency_hz < 400.0
    assert any("does not decay" in problem for problem in check_excitation(experiment))
    with pytest.raises(ValueError, match="no stabilising hold") as refusal:
        stabilising_hold(plant)
    faster = plant.loop.period_s / 2.0  # the refusal's suggestion, which must hold
    assert f"at {faster * 1e3:g} ms the default hold decays" in str(refusal.value)
    hold, _ = stabilising_hold(with_period(plant, faster))
    assert hold == stabilising_loop(faster)
    record = run_in_process(experiment)  # run anyway: the data show the growth
    problems = check_excitation_run(experiment, run_data(record))
    assert any("yaw grew" in problem for problem in problems), problems
    with pytest.raises(ValueError, match="refused"):
        identify_run(record, tmp_path / "params.yaml")


def test_the_run_watch_refuses_a_saturated_force():
    plant = PlantConfig(drive=DriveParameters(force_limit_n=0.8 * DEFAULT_EXCITATION.amplitude))
    experiment = excitation_experiment("saturating", plant)
    assert any("force limit" in problem for problem in check_excitation(experiment))
    problems = check_excitation_run(experiment, run_data(run_in_process(experiment)))
    assert any("limit" in problem for problem in problems), problems


def test_the_chain_command_refuses_the_growing_plant_with_its_reason(tmp_path, capsys):
    plant_file = experiment_file(tmp_path / "plant.yaml",
                                 growing_plant(np.random.default_rng(SEED + 1)))
    assert chain_main(["--plant", str(plant_file), "--in-process", "--output",
                       str(tmp_path / "chain")]) == 2
    reason = capsys.readouterr().err
    assert "no stabilising hold" in reason and "Hz grows e-fold" in reason
    assert not (tmp_path / "chain").exists()  # refused before anything ran


def test_a_plant_fault_in_an_in_process_run_exits_with_1(tmp_path, capsys):
    plant = PlantConfig(platform=dataclasses.replace(OURS, travel_limit_m=1e-4))
    plant_file = experiment_file(tmp_path / "plant.yaml", plant)
    assert frequency_response_main([str(plant_file), "--loop", "velocity", "--in-process",
                                    "--duration", "1", "--output", str(tmp_path)]) == 1
    reason = capsys.readouterr().err
    assert "plant faulted" in reason and "beyond the limit" in reason


def smc_file(path: Path, plant: PlantConfig) -> Path:
    """The SMC designed on ``plant``'s true parameters, as design-smc writes it."""
    write_experiment_file(path, "smc_design", "smc", SmcParameters(design_model=plant.platform),
                          "the SMC on the true parameters", changed_only=False)
    return path


def test_reduce_to_pdf_refuses_gains_that_no_lowering_makes_stable(tmp_path, capsys):
    """The analytical model's yaw mode has no damping at all. A period of computation delay
    turns the PDF's velocity feedback into negative damping there, at any gain; the same
    gains without the delay hold it, which is the claim's check."""
    plant = DRAWN["light_soft_analytical"]
    smc = smc_file(tmp_path / "smc.yaml", plant)
    output = tmp_path / "pdf.yaml"
    assert reduce_main([str(smc), "--plant", str(experiment_file(tmp_path / "plant.yaml", plant)),
                        "--output", str(output)]) == 2
    reason = capsys.readouterr().err
    assert "the loop is unstable at the critical-damping factor" in reason
    assert "Hz mode grows" in reason and "no factor up to 1000 is stable" in reason
    assert not output.exists()
    high = unlowered_pdf(read_experiment_file(smc).controller_config(),
                         plant.loop.period_s)
    critical = critical_damping_factor(high, plant, plant.loop.period_s)
    assert not assess(high, plant, critical, plant.loop.period_s).stable
    assert assess(high, plant, critical, 0.0).stable  # the delay is the cause


def test_reduce_to_pdf_refuses_an_unstable_factor_and_names_a_stable_one(tmp_path, capsys):
    plant = DRAWN[THROUGH_THE_GRAPH]
    smc = smc_file(tmp_path / "smc.yaml", plant)
    plant_file = experiment_file(tmp_path / "plant.yaml", plant)
    output = tmp_path / "pdf.yaml"
    assert reduce_main([str(smc), "--plant", str(plant_file), "--factor", "9",
                        "--output", str(output)]) == 2
    reason = capsys.readouterr().err
    assert "--factor 9 makes the lowered loop unstable on this plant" in reason
    assert not output.exists()
    named = float(reason.split("the smallest stable factor above critical damping (")[1]
                  .split(") is ")[1].split()[0])
    high = unlowered_pdf(read_experiment_file(smc).controller_config(),
                         plant.loop.period_s)
    assert assess(high, plant, named, plant.loop.period_s).stable
    step = (CRITICAL_SEARCH_MAX_FACTOR ** (1.0 / (CRITICAL_SEARCH_POINTS - 1)))
    assert not assess(high, plant, named / step, plant.loop.period_s).stable
    assert reduce_main([str(smc), "--plant", str(plant_file), "--factor", f"{named!r}",
                        "--output", str(output)]) == 0  # the named one is accepted
    assert read_experiment_file(output).controller_config().pk1v == pytest.approx(
        high.pk1v / named)
