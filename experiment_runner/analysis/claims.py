"""The paper's quantitative claims as data, each with the check that decides it.

A claim's check reads ``measured``: experiment names mapped to ``metrics.summarise_run``
dicts, plus derived entries (``"reduction"``: {"pk1v": ..., "pk2v": ...}, the gains the SMC's
reduction to PDF gives). Comparisons between runs read ``difference_from`` entries, so the
run named second in those claims must be summarised with ``baselines={first name: run}``.
Which experiments a claim reads is one mapping, ``DEFAULT_EXPERIMENTS``, overridable per claim.

Each claim's text says what is measured and how "holds" is decided: a threshold the paper
gives, the paper's own rounding of a number, or a comparison between runs. Where the paper
gives no number ("quite small", "very similar") the threshold is ours, SIMILAR_RELATIVE_RMS,
said so in the text and fixed before any run was measured. A check that lacks a measurement,
or whose comparison cannot be decided (e.g. neither run settles), gives holds = None.

A claim that does not hold is measured again, by the same rule, on a ``CounterExperiment``:
the runs with the cause its explanation names removed (``Claim.on``). The numbers an
explanation states are ``Prediction``s, set beside what a bag measured.
"""
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

from experiment_runner.analysis.metrics import DEFAULT_VIBRATION_BAND_HZ

SIMILAR_RELATIVE_RMS = 0.05  # our reading of "quite small" / "very similar": 5 % of the range

CENTROID = ("x", "y", "z")
ROTATIONS = ("roll", "pitch", "yaw")


class MissingMeasurementError(LookupError):
    """A claim needs a number that ``measured`` does not hold."""


class Verdict(NamedTuple):
    measured: str
    holds: bool | None
    bags: tuple[str, ...]  # the experiments measured, to be resolved to bag paths
    note: str


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    paper_value: str
    rule: Callable[..., Verdict]  # rule(measured, names=experiments)
    experiments: tuple[str, ...]

    def evaluate(self, measured: Mapping) -> Verdict:
        """The rule's verdict, or an undecided one naming what was not measured."""
        try:
            return self.rule(measured, names=self.experiments)
        except MissingMeasurementError as missing:
            return Verdict("not measured", None, self.experiments, str(missing))

    def on(self, replaces: Mapping[str, str]) -> "Claim":
        """The same claim and rule, with some of its experiments replaced by others."""
        unknown = set(replaces) - set(self.experiments)
        if unknown:
            raise ValueError(f"{self.id}: does not read {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, experiments=tuple(replaces.get(name, name)
                                                           for name in self.experiments))


def evaluate_claims(claims: Sequence[Claim], measured: Mapping) -> list[tuple[Claim, Verdict]]:
    return [(claim, claim.evaluate(measured)) for claim in claims]


@dataclass(frozen=True)
class CounterExperiment:
    """The claim's runs with the cause an explanation names removed, and only that."""

    removes: str  # the cause, in words
    replaces: Mapping[str, str]  # the claim's experiment -> the same run without the cause

    def evaluate(self, claim: Claim, measured: Mapping) -> Verdict:
        return claim.on(self.replaces).evaluate(measured)


@dataclass(frozen=True)
class Prediction:
    """A number an explanation states, to set beside what a bag measures.

    It agrees if the measurement is within ``relative_tolerance`` of it (our threshold, fixed
    with the explanation), or, for a ``bound``, if the measurement's magnitude does not exceed it.
    """

    quantity: str
    value: float
    unit: str
    experiment: str
    path: tuple[str, ...]  # in the experiment's summarise_run dict
    relative_tolerance: float = 0.1
    bound: bool = False

    def compare(self, measured: Mapping) -> dict:
        """{"quantity", "predicted", "measured", "experiment", "agrees", "text"}; measured and
        agrees are None where the bag lacks the number."""
        try:
            value = float(_lookup(measured, self.experiment, *self.path))
        except (MissingMeasurementError, TypeError):
            value = None
        if value is None or not math.isfinite(value):
            agrees = None
        elif self.bound:
            agrees = abs(value) <= self.value
        else:
            agrees = abs(value - self.value) <= self.relative_tolerance * abs(self.value)
        rule = ("at most" if self.bound
                else f"within {self.relative_tolerance:.0%} of")
        text = (f"{self.quantity}: predicted {rule} {format_quantity(self.value, self.unit)}, "
                f"measured {format_quantity(value, self.unit)} ({self.experiment})")
        return {"quantity": self.quantity, "predicted": self.value, "measured": value,
                "experiment": self.experiment, "agrees": agrees, "text": text}


# ---------------------------------------------------------------- formatting

_PREFIXES = ((1e-9, "n"), (1e-6, "µ"), (1e-3, "m"), (1.0, ""))


def format_quantity(value, unit="", digits=3) -> str:
    """``value`` in ``unit`` with an SI prefix (n, µ, m) for small values: 1.5e-6 m -> 1.5 µm;
    below a nano-unit, scientific notation."""
    if value is None:
        return "n/a"
    if math.isinf(value):
        return f"{'-' if value < 0 else ''}∞ {unit}".rstrip()
    value = float(f"{value:.{digits}g}")  # round first, so that 0.9999e-3 becomes 1 m-unit
    if not unit or value == 0 or abs(value) >= 1.0 or abs(value) < _PREFIXES[0][0]:
        return f"{value:.{digits}g} {unit}".rstrip()
    scale, prefix = next((s, p) for s, p in reversed(_PREFIXES) if abs(value) >= s)
    return f"{value / scale:.{digits}g} {prefix}{unit}"


def _plain(value) -> str:
    return "n/a" if value is None else f"{value:.3g}"


# ---------------------------------------------------------------- reading measured numbers


def _lookup(measured: Mapping, name: str, *path: str):
    value = measured.get(name)
    if value is None:
        raise MissingMeasurementError(f"{name}: not measured")
    for depth, key in enumerate(path):
        if not isinstance(value, Mapping) or value.get(key) is None:
            raise MissingMeasurementError(f"{name}: no {'.'.join(path[:depth + 1])}")
        value = value[key]
    return value


def _settling(measured, name) -> tuple[float, str]:
    """Settling time of the travel (inf if it never settled) and a description of it."""
    travel = _lookup(measured, name, "travel")
    band = f"band ±{format_quantity(travel['settle_band_m'], 'm')}"
    if travel["settled"]:
        settling = travel["settling_time_s"]
        return settling, f"{format_quantity(settling, 's')} ({band})"
    steady = measured[name].get("tracking") or {}
    error = format_quantity(steady.get("steady_state_error_m"), "m")
    return math.inf, f"not settled in the record ({band}; final mean travel error {error})"


def _worst_vibration(measured, name, signals) -> tuple[float, str]:
    """The largest half peak-to-peak vibration among ``signals`` of a run, and which it is."""
    amplitudes = {signal: _lookup(measured, name, "vibration", signal, "half_peak_to_peak")
                  for signal in signals}
    worst = max(amplitudes, key=amplitudes.get)
    unit = measured[name]["vibration"][worst]["unit"]
    return amplitudes[worst], f"±{format_quantity(amplitudes[worst], unit)} ({worst})"


def _vibration_context(measured, name, signals) -> str:
    """Every signal's vibration, its unfiltered amplitude and the window, for a note."""
    summary = _lookup(measured, name)
    parts = []
    for signal in signals:
        entry = _lookup(measured, name, "vibration", signal)
        amplitude = format_quantity(entry["half_peak_to_peak"], entry["unit"])
        unfiltered = format_quantity(entry["half_peak_to_peak_unfiltered"], entry["unit"])
        frequency = format_quantity(entry["dominant_frequency_hz"], "Hz")
        parts.append(f"{signal} ±{amplitude} at {frequency} (unfiltered ±{unfiltered})")
    band = summary["settings"]["vibration_band_hz"]
    start, end = summary["vibration_window_s"]
    return (f"{', '.join(parts)}; band {band} Hz, window {start:.3f}-{end:.3f} s "
            f"({summary['vibration_window_basis']})")


def _relative_difference(measured, name, baseline) -> float:
    return _lookup(measured, name, "difference_from", baseline, "travel_relative_rms")


def _less(a: float, b: float, *, or_equal=False) -> bool | None:
    """a < b (or a <= b), undecided when both are infinite (e.g. neither run settled)."""
    if math.isinf(a) and math.isinf(b):
        return None
    return a <= b if or_equal else a < b


def _all(decisions) -> bool | None:
    """False if any is False, else None if any is undecided, else True."""
    decisions = list(decisions)
    if False in decisions:
        return False
    return None if None in decisions else True


# ---------------------------------------------------------------- checks


def _settles_within(measured, names, *, limit_s):
    """One run's travel settling time against the paper's upper bound."""
    (name,) = names
    value, description = _settling(measured, name)
    return Verdict(description, value < limit_s, names,
                   f"holds if below {format_quantity(limit_s, 's')}")


def _vibrates_below(measured, names, *, signals, limit, unit):
    """One run's worst vibration among ``signals`` against the paper's upper bound."""
    (name,) = names
    value, description = _worst_vibration(measured, name, signals)
    return Verdict(description, value < limit, names,
                   f"holds if below ±{format_quantity(limit, unit)}; "
                   f"{_vibration_context(measured, name, signals)}")


def _model_difference(measured, names):
    analytical, high_fidelity = names
    relative = _relative_difference(measured, high_fidelity, analytical)
    difference = _lookup(measured, high_fidelity, "difference_from", analytical)
    return Verdict(
        f"{relative:.2%} of the travel range (RMS)", relative < SIMILAR_RELATIVE_RMS, names,
        f"travel RMS {format_quantity(difference['travel_rms_m'], 'm')}, max "
        f"{format_quantity(difference['travel_max_abs_m'], 'm')} over a range of "
        f"{format_quantity(difference['travel_range_m'], 'm')}; yaw max "
        f"{format_quantity(difference['yaw_max_abs_rad'], 'rad')}")


def _gain_ranking(measured, names):
    good, bad = names[:2], names[2:]
    settling = {name: _settling(measured, name) for name in names}
    vibration = {name: _worst_vibration(measured, name, CENTROID) for name in names}
    holds = _all(decision for g in good for b in bad for decision in (
        _less(settling[g][0], settling[b][0], or_equal=True),
        _less(vibration[g][0], vibration[b][0], or_equal=True)))
    measured_text = "; ".join(f"{name}: {settling[name][1]}, {vibration[name][1]}"
                              for name in names)
    return Verdict(measured_text, holds, names,
                   "holds if each of the first two settles no later and vibrates no more "
                   "(worst of x, y, z) than each of the last two")


def _faster(measured, names):
    fast, slow = names
    (fast_s, fast_text), (slow_s, slow_text) = _settling(measured, fast), _settling(measured, slow)
    return Verdict(f"{fast}: {fast_text}; {slow}: {slow_text}", _less(fast_s, slow_s), names,
                   "holds if the first settles earlier")


def _loading(measured, names):
    nominal, *loaded = names
    relative = {name: _relative_difference(measured, name, nominal) for name in loaded}
    worst = max(relative.values())
    return Verdict(", ".join(f"{name}: {value:.2%}" for name, value in relative.items()),
                   worst < SIMILAR_RELATIVE_RMS, names,
                   f"RMS travel difference from {nominal}, relative to its travel range; holds "
                   f"if below {SIMILAR_RELATIVE_RMS:.0%} for every payload")


PAPER_REDUCTION = (13800.0, -1290.0)  # Sec. 8, PK1V and PK2V at three significant figures
REDUCTION_TOLERANCE = (50.0, 5.0)  # half a unit of the third figure of each


def matches_paper_reduction(pk1v: float, pk2v: float) -> bool:
    """The reduction claim's rule: PK1V and PK2V equal to the paper's at its three figures."""
    return all(abs(value - paper) <= tolerance for value, paper, tolerance in zip(
        (pk1v, pk2v), PAPER_REDUCTION, REDUCTION_TOLERANCE, strict=True))


def _reduction_gains(measured, names):
    (name,) = names
    pk1v, pk2v = _lookup(measured, name, "pk1v"), _lookup(measured, name, "pk2v")
    mass = measured[name].get("design_mass_kg")
    at_mass = f" at m = {mass:.4g} kg" if mass is not None else ""
    return Verdict(f"PK1V = {pk1v:.6g}, PK2V = {pk2v:.6g}{at_mass}",
                   matches_paper_reduction(pk1v, pk2v), names,
                   "holds if equal to the paper's values at its three significant figures "
                   "(|PK1V - 13800| <= 50, |PK2V + 1290| <= 5); computed from the design "
                   "model's m and the SMC's lambda1, K1, phi1 alone: it checks the reduction's "
                   "algebra on those values, not the plant")


def _high_gains_vibrate(measured, names, *, smooth_limit_m):
    """Vibrating means larger than the reduced gains' and beyond what the paper calls smooth
    for them (its +-0.2 um): a tie at noise level does not make a vibration."""
    high, reduced = names
    amplitude = {name: _worst_vibration(measured, name, ("y",))[0] for name in names}
    high_y = _lookup(measured, high, "vibration", "y")
    ratio = amplitude[high] / amplitude[reduced] if amplitude[reduced] else math.inf
    return Verdict(
        f"travel error ±{format_quantity(amplitude[high], 'm')} vs "
        f"±{format_quantity(amplitude[reduced], 'm')} ({ratio:.3g} times)",
        amplitude[high] > max(amplitude[reduced], smooth_limit_m), names,
        f"holds if the high gains' travel vibration exceeds both the reduced gains' and "
        f"±{format_quantity(smooth_limit_m, 'm')}; high gains: "
        f"{format_quantity(high_y['dominant_frequency_hz'], 'Hz')}, envelope decay rate "
        f"{_plain(high_y['decay_rate_per_s'])} 1/s (about 0: sustained)")


def _settles_in_about(measured, names, *, paper_value_s, decimals):
    """The paper's "about v": holds if the settling time rounds to v at v's own precision."""
    (name,) = names
    value, description = _settling(measured, name)
    scale = 10 ** decimals  # rounding half up, in units of the paper's last digit
    holds = math.isfinite(value) and math.floor(value * scale + 0.5) == round(
        paper_value_s * scale)
    low, high = paper_value_s - 0.5 / scale, paper_value_s + 0.5 / scale
    return Verdict(description, holds, names,
                   f"holds if it rounds to {paper_value_s} s, i.e. lies in [{low:g}, {high:g}) s")


def _pdf_better(measured, names):
    pdf, smc = names
    settling = {name: _settling(measured, name) for name in names}
    centroid = {name: _worst_vibration(measured, name, CENTROID) for name in names}
    rotation = {name: _worst_vibration(measured, name, ROTATIONS) for name in names}
    holds = _all(_less(quantity[pdf][0], quantity[smc][0])
                 for quantity in (settling, centroid, rotation))
    return Verdict(
        "; ".join(f"{name}: {settling[name][1]}, centroid {centroid[name][1]}, rotation "
                  f"{rotation[name][1]}" for name in names), holds, names,
        "holds if the PDF settles earlier and vibrates less, in the centroid and in rotation")


def _pdf_less_robust(measured, names):
    pdf_nominal, pdf_loaded, smc_nominal, smc_loaded = names
    pdf = _relative_difference(measured, pdf_loaded, pdf_nominal)
    smc = _relative_difference(measured, smc_loaded, smc_nominal)
    return Verdict(f"PDF {pdf:.2%}, SMC {smc:.2%} of the travel range", pdf > smc, names,
                   "RMS travel change with the payload, relative to the nominal run's range; "
                   "holds if the PDF's is larger")


def _chatter(measured, name) -> float:
    return max(_lookup(measured, name, "command_force", motor, "high_pass_rms_n")
               for motor in ("motor_1", "motor_2"))


def _cyclic_chattering(measured, names):
    smc, *others = names
    chatter = {name: _chatter(measured, name) for name in names}
    cutoff = _lookup(measured, smc, "settings", "chattering_cutoff_hz")
    return Verdict(", ".join(f"{name}: {format_quantity(value, 'N')}"
                             for name, value in chatter.items()),
                   all(chatter[smc] > chatter[other] for other in others), names,
                   f"RMS of the force command above {cutoff:g} Hz (worst motor); holds if the "
                   "SMC's exceeds every PDF's")


def _cyclic_best(measured, names):
    best, *others = names
    rms = {name: _lookup(measured, name, "tracking", "rms_m") for name in names}
    return Verdict(", ".join(f"{name}: {format_quantity(value, 'm')}"
                             for name, value in rms.items()),
                   all(rms[best] < rms[other] for other in others), names,
                   "RMS travel tracking error over the record; holds if the first is smallest")


# ---------------------------------------------------------------- the claims

DEFAULT_EXPERIMENTS: dict[str, tuple[str, ...]] = {
    "model_difference_small": ("open_loop_analytical", "open_loop_high_fidelity"),
    "smc_k32_k40_better": ("smc_k32_high_fidelity", "smc_k40_high_fidelity",
                           "smc_k50_high_fidelity", "smc_k64_high_fidelity"),
    "smc_k40_faster_than_k32": ("smc_k40_high_fidelity", "smc_k32_high_fidelity"),
    "smc_settling": ("smc_k40_high_fidelity",),
    "smc_lateral_vibration": ("smc_k40_high_fidelity",),
    "smc_rotation_vibration": ("smc_k40_high_fidelity",),
    "smc_loading_insensitive": ("smc_payload_0kg", "smc_payload_2kg", "smc_payload_5kg"),
    "reduction_gains": ("reduction",),
    "pdf_high_gains_vibrate": ("pdf_paper_high_fidelity", "pdf_reduced_high_fidelity"),
    "pdf_reduced_settling": ("pdf_reduced_high_fidelity",),
    "pdf_reduced_vibration": ("pdf_reduced_high_fidelity",),
    "pdf_reduced_rotation": ("pdf_reduced_high_fidelity",),
    "pdf_better_than_smc": ("pdf_reduced_high_fidelity", "smc_k40_high_fidelity"),
    "pdf_less_robust": ("pdf_reduced_payload_0kg", "pdf_reduced_payload_5kg",
                        "smc_payload_0kg", "smc_payload_5kg"),
    "cyclic_smc_chatters": ("cyclic_smc", "cyclic_pdf_paper", "cyclic_pdf_reduced"),
    "cyclic_pdf_reduced_best": ("cyclic_pdf_reduced", "cyclic_smc", "cyclic_pdf_paper"),
    "cyclic_smc_chatters_practice": ("cyclic_smc", "cyclic_pdf_paper_practice",
                                     "cyclic_pdf_reduced_practice"),
    "cyclic_pdf_reduced_best_practice": ("cyclic_pdf_reduced_practice", "cyclic_smc",
                                         "cyclic_pdf_paper_practice"),
}

_SIMILAR = f"{SIMILAR_RELATIVE_RMS:.0%}"
_BAND = f"(band-limited as summarised, by default above {DEFAULT_VIBRATION_BAND_HZ[0]:g} Hz)"
_PRACTICE = ("the same PK1V / PK2V with a position loop and full position, velocity-loop and "
             "acceleration feed-forward; not in the paper")
_CLAIMS = {  # id: (text, paper value, check)
    "model_difference_small": (
        "Analytical and solid (high-fidelity) models from the same initial conditions differ "
        "little (Sec. 6). Measured: RMS travel difference relative to the travel range; holds "
        f"if below {_SIMILAR} (our threshold: the paper gives no number).",
        "quite small", _model_difference),
    "smc_k32_k40_better": (
        "K1 = 32 and 40 perform better than 50 and 64. Measured: travel settling time and "
        "worst centroid vibration; holds if 32 and 40 are no worse in both than 50 and 64.",
        "K1 = 32, 40 better", _gain_ranking),
    "smc_k40_faster_than_k32": (
        "With K1 = 40 the system converges faster than with K1 = 32. Measured: travel "
        "settling time; holds if K1 = 40's is shorter.", "K1 = 40 faster", _faster),
    "smc_settling": (
        "SMC (K1 = 40, high-fidelity) settling time below 400 ms (Figs. 6-10). Measured: travel "
        "settling time into the summary's band.", "< 400 ms",
        partial(_settles_within, limit_s=0.4)),
    "smc_lateral_vibration": (
        "SMC sustained lateral vibration below ±2 µm (Figs. 6-8). Measured: half peak-to-peak "
        f"of the centroid's x (lateral, across the rails) after settling {_BAND}.", "< ±2e-6 m",
        partial(_vibrates_below, signals=("x",), limit=2e-6, unit="m")),
    "smc_rotation_vibration": (
        "SMC rotation vibration below 1e-4 rad about x, y and z (Fig. 9). Measured: worst half "
        f"peak-to-peak of roll, pitch, yaw error after settling {_BAND}.", "< 1e-4 rad",
        partial(_vibrates_below, signals=ROTATIONS, limit=1e-4, unit="rad")),
    "smc_loading_insensitive": (
        "Different payloads leave the SMC's response very similar (Fig. 11). Measured: RMS "
        "travel difference from the unloaded run relative to its travel range; holds if below "
        f"{_SIMILAR} for every payload (our threshold: the paper gives no number).",
        "very similar responses", _loading),
    "reduction_gains": (
        "Linearising and reducing the SMC gives the PDF gains PK1V = 13800, PK2V = -1290 "
        "(Sec. 8). Measured: the design tool's reduction of the chosen SMC (K1 = 40) on the "
        "design model's mass m; no bag: this checks the algebra given m, lambda1, K1, phi1, "
        "not the plant (the paper gives none of m, lambda1, phi1).", "13800 / -1290",
        _reduction_gains),
    "pdf_high_gains_vibrate": (
        "PDF with PK1V = 13800, PK2V = -1290 on the solid model vibrates around the equilibrium,"
        " the reduced gains do not (Figs. 15, 16). Measured: half peak-to-peak of the travel "
        f"error after settling {_BAND}; holds if the high gains' is larger than the reduced "
        "gains' and than the ±0.2 µm the paper reports for the smooth, reduced result.",
        "vibrating vs smooth", partial(_high_gains_vibrate, smooth_limit_m=2e-7)),
    "pdf_reduced_settling": (
        "PDF with PK1V = 1600, PK2V = -149.56 converges in about 0.2 s (Fig. 17). Measured: "
        "travel settling time into the summary's band.", "about 0.2 s",
        partial(_settles_in_about, paper_value_s=0.2, decimals=1)),
    "pdf_reduced_vibration": (
        "Reduced PDF sustained vibration below ±0.2 µm (Fig. 18). Measured: worst half "
        f"peak-to-peak of the centroid's x and travel error after settling {_BAND}.",
        "< ±2e-7 m",
        partial(_vibrates_below, signals=("x", "y"), limit=2e-7, unit="m")),
    "pdf_reduced_rotation": (
        "Reduced PDF orientation changes below 1e-6 rad about x, y and z (Fig. 19). Measured: "
        f"worst half peak-to-peak of roll, pitch, yaw error after settling {_BAND}.",
        "< 1e-6 rad",
        partial(_vibrates_below, signals=ROTATIONS, limit=1e-6, unit="rad")),
    "pdf_better_than_smc": (
        "The reduced PDF performs better than the original SMC (Sec. 8; bought with "
        "robustness, see pdf_less_robust). Measured: settling time, worst centroid and "
        "rotation vibration; holds if the PDF is better in all three.", "PDF better",
        _pdf_better),
    "pdf_less_robust": (
        "The PDF's advantage is achieved by sacrificing robustness (Sec. 8). Measured: RMS "
        "travel change with the payload, PDF vs SMC; holds if the PDF's is larger.",
        "PDF less robust", _pdf_less_robust),
    "cyclic_smc_chatters": (
        "In the 30 mm cyclic motion the SMC exhibits chattering (Fig. 20; the paper's legend "
        "is ambiguous about which three runs are shown). Measured: RMS of the force command "
        "above the chattering cut-off; holds if the SMC's exceeds both PDF runs'.",
        "SMC chatters", _cyclic_chattering),
    "cyclic_pdf_reduced_best": (
        "In the 30 mm cyclic motion the reduced PDF performs best (Fig. 20). Measured: RMS "
        "travel tracking error; holds if the reduced PDF's is the smallest.",
        "reduced PDF best", _cyclic_best),
    "cyclic_smc_chatters_practice": (
        f"cyclic_smc_chatters with both PDF runs as FANUC drives are run ({_PRACTICE}). "
        "Measured and decided as that claim.", "SMC chatters", _cyclic_chattering),
    "cyclic_pdf_reduced_best_practice": (
        f"cyclic_pdf_reduced_best with both PDF runs as FANUC drives are run ({_PRACTICE}). "
        "Measured and decided as that claim.", "reduced PDF best", _cyclic_best),
}


def paper_claims(experiments: Mapping[str, Sequence[str]] | None = None) -> list[Claim]:
    """The claims, reading the experiments of DEFAULT_EXPERIMENTS updated by ``experiments``
    ({claim id: names}, same order and count as the default)."""
    unknown = set(experiments or {}) - set(DEFAULT_EXPERIMENTS)
    if unknown:
        raise ValueError(f"no such claims: {', '.join(sorted(unknown))}")
    chosen = {**DEFAULT_EXPERIMENTS, **{k: tuple(v) for k, v in (experiments or {}).items()}}
    for claim_id, names in chosen.items():
        if len(names) != len(DEFAULT_EXPERIMENTS[claim_id]):
            raise ValueError(f"{claim_id}: expected {len(DEFAULT_EXPERIMENTS[claim_id])} "
                             f"experiments, got {len(names)}")
    return [Claim(claim_id, text, paper_value, check, chosen[claim_id])
            for claim_id, (text, paper_value, check) in _CLAIMS.items()]
