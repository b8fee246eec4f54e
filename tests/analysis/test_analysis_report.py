"""The report: both files written, one table row per claim, the bag paths as given."""
import json
import os
import re

import pytest
from analysis_synthetic_runs import make_run

from experiment_runner.analysis import claims, figures, metrics, report

CONFIRMING = claims.CounterExperiment("the test's mass", {"reduction": "reduction_at_paper"})
REFUTING = claims.CounterExperiment("a wrong cause", {"reduction": "reduction"})
PREDICTION = claims.Prediction("PK1V", 14000.0, "N/m", "reduction", ("pk1v",), 0.01)


def write(tmp_path, counter):
    """The report on hand-made runs: reduction_gains fails; ``counter`` is its one
    counter-experiment."""
    results = tmp_path / "results"
    bags = {name: tmp_path / "bags" / name for name in (
        "smc_k40_high_fidelity", "pdf_reduced_high_fidelity", "cyclic_smc")}
    runs = {"smc_k40_high_fidelity": make_run(), "pdf_reduced_high_fidelity": make_run(
        damping=1.0 - 1e-9, vibration_m=1e-8), "cyclic_smc": make_run(dither_n=1.0)}
    measured = {name: metrics.summarise_run(run) for name, run in runs.items()}
    measured["reduction"] = {"pk1v": 14000.0, "pk2v": -1290.0}  # off the paper: must fail
    measured["reduction_at_paper"] = {"pk1v": 13800.0, "pk2v": -1290.0}
    figure = figures.plot_step_responses(
        [(name, run) for name, run in runs.items()], results / "figures" / "steps.png")
    runs_info = {name: {"bag": path, "controller": name.split("_")[0]}
                 for name, path in bags.items()}
    all_claims = claims.paper_claims()
    paths = report.write_report(
        results, measured, all_claims,
        [report.ReportFigure(figure, "Step responses", ("smc_k40_high_fidelity",))], runs_info,
        explanations={"reduction_gains": "a test explanation"},
        counter_experiments={"reduction_gains": (counter,)},
        predictions={"reduction_gains": (PREDICTION,)})
    return results, paths, all_claims, bags, measured


@pytest.fixture
def written(tmp_path):
    return write(tmp_path, CONFIRMING)


def claims_table(text):
    return [line for line in text.splitlines() if line.startswith("| **")]


def test_report_writes_both_files(written):
    results, (report_md, metrics_json), *_ = written
    assert report_md == results / "report.md" and report_md.stat().st_size > 0
    assert metrics_json == results / "metrics.json"
    json.loads(metrics_json.read_text(), parse_constant=pytest.fail)  # no NaN or Infinity


def test_claims_table_has_one_row_per_claim_and_the_given_bags(written):
    results, (report_md, _), all_claims, bags, _ = written
    rows = claims_table(report_md.read_text())
    assert len(rows) == len(all_claims)
    given = {name: os.path.relpath(path, results) for name, path in bags.items()}
    for claim, row in zip(all_claims, rows, strict=True):
        assert row.startswith(f"| **{claim.id}**")
        cited = re.findall(r"`([^`]+)`", row.split(" | ")[-2])
        assert len(cited) == len(claim.experiments)
        for name, path in zip(claim.experiments, cited, strict=True):
            expected = {"reduction": "reduction (derived)"}.get(name, f"{name} (not run)")
            assert path == given.get(name, expected)
        assert row.endswith(("| yes |", "| no |", "| undecided |"))


def test_report_sections_embed_figures_and_explain_failures(written):
    results, (report_md, metrics_json), _, bags, measured = written
    text = report_md.read_text()
    assert "![Step responses](figures/steps.png)" in text
    assert "### smc_k40_high_fidelity" in text
    assert "## Where our model disagrees with the paper, and why" in text
    payload = json.loads(metrics_json.read_text())
    failing = [c["id"] for c in payload["claims"] if c["holds"] is False]
    for claim_id in failing:
        assert f"### {claim_id}" in text
    assert "reduction_gains" in failing
    section = text.split("### reduction_gains", 1)[1]
    assert "- why (confirmed by the counter-experiment): a test explanation" in section
    assert "counter-experiment without the test's mass: PK1V = 13800" in section
    assert "PK1V: predicted within 1% of 1.4e+04 N/m, measured 1.4e+04 N/m" in section
    entry = next(c for c in payload["claims"] if c["id"] == "reduction_gains")
    assert entry["counter_experiments"] == [
        {"removes": "the test's mass", "bags": ["reduction_at_paper (derived)"],
         "measured": "PK1V = 13800, PK2V = -1290", "holds": True}]
    assert entry["explained"] is True and entry["explanation_numbers"][0]["agrees"] is True
    assert all("counter_experiments" not in c for c in payload["claims"] if c["holds"])


def test_an_explanation_its_counter_experiment_does_not_confirm_is_not_printed(tmp_path):
    _, (report_md, metrics_json), *_ = write(tmp_path, REFUTING)
    section = report_md.read_text().split("### reduction_gains", 1)[1].split("###", 1)[0]
    assert "a test explanation" not in section
    assert "- unexplained: removing the cause we named" in section
    assert "Unexplained: reduction_gains" in report_md.read_text()
    entry = next(c for c in json.loads(metrics_json.read_text())["claims"]
                 if c["id"] == "reduction_gains")
    assert entry["counter_experiments"][0]["holds"] is False and entry["explained"] is False


def test_metrics_json_carries_the_bags_and_the_measurements(written):
    results, (_, metrics_json), all_claims, bags, measured = written
    payload = json.loads(metrics_json.read_text())
    for name, path in bags.items():
        assert payload["experiments"][name]["bag"] == os.path.relpath(path, results)
        assert payload["experiments"][name]["metrics"]["travel"]["step_m"] == pytest.approx(
            measured[name]["travel"]["step_m"])
    assert payload["derived"]["reduction"]["pk1v"] == 14000.0
    assert len(payload["claims"]) == len(all_claims)
