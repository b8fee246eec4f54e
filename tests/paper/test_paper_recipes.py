"""The paper's recipes: every claim and figure finds its runs, the set fits its time budget,
and the reduction the claims read is the SMC design's (no graph)."""
import dataclasses

import numpy as np
import pytest

from experiment_runner import paper
from experiment_runner.analysis.claims import DEFAULT_EXPERIMENTS
from servo_controller.laws.smc import SmcParameters, design_smc

DERIVED = {"reduction"}


@pytest.fixture(scope="module")
def names():
    return {recipe.name for recipe in paper.paper_recipes()}


def test_every_claim_and_figure_reads_runs_that_the_recipes_make(names):
    wanted = {**DEFAULT_EXPERIMENTS, **paper.CLAIM_EXPERIMENTS}
    for claim_id, experiments in wanted.items():
        assert set(experiments) - DERIVED <= names, claim_id
    for figure in paper.paper_figures():
        assert set(figure.experiments) <= names, figure.file_name
    for recipe in paper.paper_recipes():
        assert set(recipe.baselines) <= names, recipe.name


def test_the_paper_gains_and_the_benches_are_as_stated():
    recipes = {recipe.name: recipe.experiment for recipe in paper.paper_recipes()}
    assert [recipes[f"smc_k{k:g}_high_fidelity"].controller_config().k1
            for k in (32, 64, 50, 40)] == [32, 64, 50, 40]
    high = recipes["pdf_paper_high_fidelity"].controller_config()
    reduced = recipes["pdf_reduced_high_fidelity"].controller_config()
    assert (high.pk1v, high.pk2v, reduced.pk1v, reduced.pk2v) == (13800, -1290, 1600, -149.56)
    assert high.feedback_source == "scales"
    assert recipes["pdf_paper_high_fidelity"].plant.drive.computation_delay_s == 1e-3
    assert recipes["pdf_paper_analytical"].plant.drive.computation_delay_s == 0.0
    assert recipes["smc_payload_heavy"].plant.platform.payload_mass_kg == 5.0
    assert recipes["smc_payload_heavy"].controller_config().design_model.payload_mass_kg == 0.0
    initial = recipes["smc_k40_initial_high_fidelity"]
    assert initial.trajectory.profile == "hold" and initial.plant.initial_platform_y_m != 0
    cyclic = recipes["cyclic_smc"].trajectory
    assert (cyclic.amplitude_m, cyclic.profile) == (0.03, "cyclic")
    for experiment in recipes.values():  # lockstep at the controllers' fastest loop
        if experiment.controller == "pdf":
            assert experiment.controller_config().velocity_loop_period_s == experiment.period_s


def test_the_whole_set_fits_its_budget_and_the_budget_scales_it():
    recipes = paper.paper_recipes()
    assert paper.estimate_wall_s(recipes) <= 6 * 60
    halved = paper.paper_recipes(paper.PaperSettings().scaled(0.5))
    assert sum(r.experiment.steps for r in halved) < 0.6 * sum(r.experiment.steps
                                                               for r in recipes)
    assert min(r.experiment.trajectory.cycles for r in halved) >= 1


def test_settings_are_changed_by_name_and_unknown_names_are_refused():
    settings = paper.PaperSettings().with_overrides({"cycles": "3", "step_amplitude_m": "0.005"})
    assert (settings.cycles, settings.step_amplitude_m) == (3, 0.005)
    with pytest.raises(ValueError, match="no_such_setting: no such setting"):
        paper.PaperSettings().with_overrides({"no_such_setting": "1"})
    with pytest.raises(ValueError, match="no such experiment: nope"):
        paper.select(paper.paper_recipes(), ["nope"])


def test_the_reduction_is_the_smc_layer_gain_and_is_proportional_to_the_mass():
    smc = SmcParameters(k1=40.0)
    reduction = paper.smc_reduction(smc)
    gain = design_smc(smc.design_model, smc).layer_gain
    assert reduction["pk1v"] == pytest.approx(gain[:, 0].mean(), rel=1e-12)
    assert reduction["pk2v"] == pytest.approx(-gain[:, 1].mean(), rel=1e-12)
    m, lam = smc.design_model.mass_kg, -smc.sliding_pole_travel
    assert reduction["pk1v"] == pytest.approx(m * smc.k1 * lam / smc.phi1 / 2, rel=1e-9)
    heavier = dataclasses.replace(smc, design_model=dataclasses.replace(
        smc.design_model, payload_mass_kg=1.0))
    ratio = paper.smc_reduction(heavier)["pk1v"] / reduction["pk1v"]
    assert ratio == pytest.approx(heavier.design_model.mass_kg / m)
    assert np.isclose(sum(reduction["pk1v_per_motor"]) / 2, reduction["pk1v"])


def test_every_explanation_names_a_claim():
    assert set(paper.claim_explanations(paper.PaperSettings())) <= set(DEFAULT_EXPERIMENTS)


def _leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _leaves(value, f"{prefix}{key}.")
    else:
        yield prefix.rstrip("."), tree


def test_each_counter_experiment_changes_only_the_cause_it_names(names):
    """A counter-experiment's run is the run it replaces with one setting changed (two for
    the gains of a moved pole, PK1V and PK2V); every claim with an explanation has one."""
    experiments = {recipe.name: recipe.experiment for recipe in paper.paper_recipes()}
    counters = paper.counter_experiments()
    assert set(paper.claim_explanations(paper.PaperSettings())) <= set(counters)
    for claim_id, claim_counters in counters.items():
        for counter in claim_counters:
            assert set(counter.replaces) <= set(DEFAULT_EXPERIMENTS[claim_id]), claim_id
            for original, replacement in counter.replaces.items():
                if original in DERIVED:
                    continue
                before = dict(_leaves(experiments[original].to_dict()))
                after = dict(_leaves(experiments[replacement].to_dict()))
                changed = {key for key in before if before[key] != after[key]} - {"name"}
                assert 1 <= len(changed) <= 2, (replacement, changed)
    for predictions in paper.claim_predictions(paper.PaperSettings()).values():
        assert {p.experiment for p in predictions} <= names


def test_the_practice_runs_keep_the_gains_and_add_the_feedforwards():
    recipes = {recipe.name: recipe.experiment for recipe in paper.paper_recipes()}
    for tag in ("paper", "reduced"):
        literal = recipes[f"cyclic_pdf_{tag}"].controller_config()
        practice = recipes[f"cyclic_pdf_{tag}_practice"].controller_config()
        assert (practice.pk1v, practice.pk2v) == (literal.pk1v, literal.pk2v)
        assert literal.velocity_loop_feedforward == literal.acceleration_feedforward == 0.0
        assert (practice.velocity_feedforward, practice.velocity_loop_feedforward,
                practice.acceleration_feedforward) == (1.0, 1.0, 1.0)
        assert practice.position_gain_per_s == paper.PaperSettings().practice_position_gain_per_s
    assert paper.smc_reduction(paper.at_paper_mass(SmcParameters(k1=40.0)))["pk1v"] == (
        pytest.approx(13800.0, rel=1e-12))
