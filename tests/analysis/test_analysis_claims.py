"""Each claim's decision rule on hand-made measurements whose verdict follows from the rule."""
import math

import pytest

from experiment_runner.analysis import claims


def summary(*, settling_s=0.3, band_m=2e-5, x=1e-6, y=1e-6, z=1e-6, rotation=1e-5,
            tracking_rms=1e-5, chatter_n=0.1, baselines=None):
    """The parts of a summarise_run dict that the checks read."""
    def vibration(amplitude, unit):
        return {"unit": unit, "half_peak_to_peak": amplitude, "rms": amplitude / 2,
                "dominant_frequency_hz": 200.0, "decay_rate_per_s": 0.0,
                "half_peak_to_peak_unfiltered": 2 * amplitude}
    settled = math.isfinite(settling_s)
    return {
        "settings": {"vibration_band_hz": [20.0, None], "chattering_cutoff_hz": 50.0},
        "travel": {"settled": settled, "settling_time_s": settling_s if settled else None,
                   "settle_band_m": band_m},
        "vibration_window_s": [0.35, 2.0], "vibration_window_basis": "after settling",
        "vibration": {"x": vibration(x, "m"), "y": vibration(y, "m"), "z": vibration(z, "m"),
                      **{name: vibration(rotation, "rad") for name in ("roll", "pitch", "yaw")}},
        "tracking": {"rms_m": tracking_rms, "steady_state_error_m": 6e-5},
        "command_force": {motor: {"high_pass_rms_n": chatter_n}
                          for motor in ("motor_1", "motor_2")},
        "difference_from": {name: {"travel_relative_rms": relative, "travel_rms_m": 1e-5,
                                   "travel_max_abs_m": 2e-5, "travel_range_m": 1e-3,
                                   "yaw_max_abs_rad": 1e-6}
                            for name, relative in (baselines or {}).items()},
    }


def verdict(claim_id, measured):
    (claim,) = [c for c in claims.paper_claims() if c.id == claim_id]
    return claim.evaluate(measured)


@pytest.mark.parametrize(("settling_s", "holds"), [(0.39, True), (0.41, False),
                                                   (math.inf, False)])
def test_smc_settling_against_the_papers_400_ms(settling_s, holds):
    result = verdict("smc_settling", {"smc_k40_high_fidelity": summary(settling_s=settling_s)})
    assert result.holds is holds
    assert result.bags == ("smc_k40_high_fidelity",)
    if math.isinf(settling_s):
        assert "not settled" in result.measured


def test_a_claim_without_its_run_is_undecided_and_says_what_is_missing():
    result = verdict("smc_settling", {})
    assert result.holds is None
    assert "smc_k40_high_fidelity" in result.note


@pytest.mark.parametrize(("x", "holds"), [(1.9e-6, True), (2.1e-6, False)])
def test_smc_lateral_vibration_reads_x_only(x, holds):
    measured = {"smc_k40_high_fidelity": summary(x=x, y=5e-6, z=5e-6)}
    assert verdict("smc_lateral_vibration", measured).holds is holds


@pytest.mark.parametrize(("rotation", "holds"), [(0.9e-6, True), (1.1e-6, False)])
def test_pdf_rotation_below_1e_6_rad(rotation, holds):
    measured = {"pdf_reduced_high_fidelity": summary(rotation=rotation)}
    assert verdict("pdf_reduced_rotation", measured).holds is holds


@pytest.mark.parametrize(("settling_s", "holds"), [(0.15, True), (0.249, True), (0.26, False),
                                                   (0.14, False), (math.inf, False)])
def test_about_0_2_s_is_the_papers_one_decimal(settling_s, holds):
    measured = {"pdf_reduced_high_fidelity": summary(settling_s=settling_s)}
    assert verdict("pdf_reduced_settling", measured).holds is holds


@pytest.mark.parametrize(("pk1v", "pk2v", "holds"), [(13750.0, -1288.0, True),
                                                     (13800.0, -1296.0, False),
                                                     (13900.0, -1290.0, False)])
def test_reduction_gains_at_the_papers_three_significant_figures(pk1v, pk2v, holds):
    assert verdict("reduction_gains", {"reduction": {"pk1v": pk1v, "pk2v": pk2v}}).holds is holds


def test_gain_ranking_needs_32_and_40_no_worse_in_settling_and_vibration():
    good = {"smc_k32_high_fidelity": summary(settling_s=0.35),
            "smc_k40_high_fidelity": summary(settling_s=0.30)}
    bad = {"smc_k50_high_fidelity": summary(settling_s=0.36, x=3e-6),
           "smc_k64_high_fidelity": summary(settling_s=0.38, z=4e-6)}
    assert verdict("smc_k32_k40_better", {**good, **bad}).holds is True
    bad["smc_k64_high_fidelity"] = summary(settling_s=0.32, z=4e-6)  # faster than K1 = 32
    assert verdict("smc_k32_k40_better", {**good, **bad}).holds is False


def test_a_comparison_of_two_runs_that_never_settle_is_undecided():
    measured = {"smc_k40_high_fidelity": summary(settling_s=math.inf),
                "smc_k32_high_fidelity": summary(settling_s=math.inf)}
    assert verdict("smc_k40_faster_than_k32", measured).holds is None
    measured["smc_k32_high_fidelity"] = summary(settling_s=0.3)
    assert verdict("smc_k40_faster_than_k32", measured).holds is False


def test_model_difference_and_loading_use_the_similarity_threshold():
    limit = claims.SIMILAR_RELATIVE_RMS
    measured = {"open_loop_high_fidelity": summary(
        baselines={"open_loop_analytical": 0.9 * limit})}
    assert verdict("model_difference_small", measured).holds is True
    measured = {"smc_payload_2kg": summary(baselines={"smc_payload_0kg": 0.5 * limit}),
                "smc_payload_5kg": summary(baselines={"smc_payload_0kg": 1.1 * limit})}
    assert verdict("smc_loading_insensitive", measured).holds is False


def test_pdf_better_than_smc_needs_all_three_and_less_robust_compares_payload_changes():
    pdf, smc = "pdf_reduced_high_fidelity", "smc_k40_high_fidelity"
    calm = {"x": 1e-7, "y": 1e-7, "z": 1e-7, "rotation": 1e-7}
    measured = {pdf: summary(settling_s=0.2, **calm),
                smc: summary(settling_s=0.35, x=1e-6, rotation=1e-5)}
    assert verdict("pdf_better_than_smc", measured).holds is True
    measured[pdf] = summary(settling_s=0.5, **calm)
    assert verdict("pdf_better_than_smc", measured).holds is False
    robust = {"pdf_reduced_payload_5kg": summary(baselines={"pdf_reduced_payload_0kg": 0.2}),
              "smc_payload_5kg": summary(baselines={"smc_payload_0kg": 0.01})}
    assert verdict("pdf_less_robust", robust).holds is True


def test_cyclic_claims_compare_chattering_and_tracking():
    measured = {"cyclic_smc": summary(chatter_n=2.0, tracking_rms=3e-5),
                "cyclic_pdf_paper": summary(chatter_n=0.5, tracking_rms=2e-5),
                "cyclic_pdf_reduced": summary(chatter_n=0.1, tracking_rms=1e-5)}
    assert verdict("cyclic_smc_chatters", measured).holds is True
    assert verdict("cyclic_pdf_reduced_best", measured).holds is True
    measured["cyclic_pdf_paper"] = summary(chatter_n=2.5, tracking_rms=0.5e-5)
    assert verdict("cyclic_smc_chatters", measured).holds is False
    assert verdict("cyclic_pdf_reduced_best", measured).holds is False


def test_high_gains_vibrate_compares_the_travel_vibration():
    measured = {"pdf_paper_high_fidelity": summary(y=5e-6),
                "pdf_reduced_high_fidelity": summary(y=1e-7)}
    result = verdict("pdf_high_gains_vibrate", measured)
    assert result.holds is True and "50 times" in result.measured
    measured["pdf_paper_high_fidelity"] = summary(y=1.5e-7)  # larger, yet smooth by the paper
    assert verdict("pdf_high_gains_vibrate", measured).holds is False


def test_experiment_names_change_in_one_mapping():
    renamed = claims.paper_claims({"smc_settling": ["smc_nominal"]})
    (claim,) = [c for c in renamed if c.id == "smc_settling"]
    assert claim.evaluate({"smc_nominal": summary()}).bags == ("smc_nominal",)
    with pytest.raises(ValueError):
        claims.paper_claims({"no_such_claim": ["x"]})
    with pytest.raises(ValueError):
        claims.paper_claims({"smc_settling": ["a", "b"]})


def test_every_claim_has_a_text_saying_how_it_is_decided_and_a_default_mapping():
    all_claims = claims.paper_claims()
    assert [c.id for c in all_claims] == list(claims.DEFAULT_EXPERIMENTS)
    assert all("holds if" in c.text or "Measured" in c.text for c in all_claims)


@pytest.mark.parametrize(("value", "unit", "text"), [
    (1.5e-6, "m", "1.5 µm"), (2e-7, "m", "200 nm"), (0.312, "s", "312 ms"),
    (13800.0, "", "1.38e+04"), (None, "m", "n/a"), (math.inf, "s", "∞ s"), (0.0, "m", "0 m"),
    (0.99999e-3, "m", "1 mm"), (3.17e-13, "rad", "3.17e-13 rad")])
def test_format_quantity(value, unit, text):
    assert claims.format_quantity(value, unit) == text


def test_a_counter_experiment_measures_the_same_claim_by_the_same_rule_on_other_runs():
    measured = {"smc_k40_high_fidelity": summary(settling_s=0.5),
                "smc_without_cause": summary(settling_s=0.3)}
    (claim,) = [c for c in claims.paper_claims() if c.id == "smc_settling"]
    counter = claims.CounterExperiment("the cause", {"smc_k40_high_fidelity": "smc_without_cause"})
    assert claim.evaluate(measured).holds is False
    result = counter.evaluate(claim, measured)
    assert result.holds is True and result.bags == ("smc_without_cause",)
    assert result.note == claim.evaluate({"smc_k40_high_fidelity": summary(settling_s=0.3)}).note
    with pytest.raises(ValueError, match="smc_settling: does not read other"):
        claim.on({"other": "x"})


@pytest.mark.parametrize(("measured_value", "bound", "agrees"), [
    (1.05, False, True), (1.2, False, False), (0.8, True, True), (-1.2, True, False),
    (None, False, None)])
def test_an_explanations_number_agrees_within_its_tolerance_or_bound(measured_value, bound,
                                                                     agrees):
    prediction = claims.Prediction("lag", 1.0, "m", "run", ("tracking", "max_abs_m"), 0.1, bound)
    measured = {} if measured_value is None else {"run": {"tracking": {"max_abs_m":
                                                                      measured_value}}}
    result = prediction.compare(measured)
    assert result["agrees"] is agrees and result["measured"] == measured_value
    assert result["text"].startswith("lag: predicted")


def test_the_reduction_rule_is_one_function_the_claim_reads():
    assert claims.matches_paper_reduction(13800.0, -1290.0)
    assert not claims.matches_paper_reduction(13742.9, -1287.3)  # 0.4 % low: rounds to 13700
    assert verdict("reduction_gains", {"reduction": {"pk1v": 13742.9, "pk2v": -1287.3}}
                   ).holds is False
