"""Figures of the design workflow (matplotlib, Agg): frequency responses and gain lowering."""
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend first)
import numpy as np  # noqa: E402

from experiment_runner.design.frequency_response import ClosedLoopResponse  # noqa: E402
from experiment_runner.design.identify import FrequencyResponse  # noqa: E402
from experiment_runner.design.reduction import LoopAssessment  # noqa: E402


def plant_response_figure(path: Path, responses: dict[str, FrequencyResponse],
                          models: dict[str, dict[str, np.ndarray]],
                          resonances: dict[str, np.ndarray]) -> Path:
    """Per channel: magnitude (with the models' responses), phase and coherence.

    ``models``: label -> channel -> complex response at the estimate's frequencies.
    ``resonances``: channel -> identified resonance frequencies (Hz), marked.
    """
    fig, axes = plt.subplots(3, len(responses), figsize=(6 * len(responses), 8), sharex="col",
                             squeeze=False)
    for column, (channel, estimate) in enumerate(responses.items()):
        magnitude, phase, coherence = axes[:, column]
        f = estimate.frequency_hz
        magnitude.loglog(f, estimate.magnitude, ".", ms=3, label="identified (bag)")
        phase.semilogx(f, estimate.phase_deg, ".", ms=3)
        for label, by_channel in models.items():
            if channel in by_channel:
                model = by_channel[channel]
                magnitude.loglog(f, np.abs(model), "-", lw=1, label=label)
                phase.semilogx(f, np.degrees(np.unwrap(np.angle(model))), "-", lw=1)
        for peak in resonances.get(channel, ()):
            magnitude.axvline(peak, color="grey", ls=":", lw=1)
            magnitude.annotate(f"{peak:.1f} Hz", (peak, magnitude.get_ylim()[1]),
                               fontsize=8, ha="left", va="top")
        coherence.semilogx(f, estimate.coherence, ".", ms=3)
        magnitude.set_title(f"{channel}: force to scales ({estimate.unit})")
        magnitude.legend(fontsize=8)
        _label_phase_and_coherence(phase, coherence)
    return _saved(fig, path)


def _label_phase_and_coherence(phase, coherence) -> None:
    phase.set_ylabel("phase (deg)")
    coherence.set_ylabel("coherence")
    coherence.set_ylim(0.0, 1.05)
    coherence.set_xlabel("frequency (Hz)")


def _saved(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


COHERENT = 0.5
"""Phase points are drawn where the coherence is at least this."""


def closed_loop_figure(path: Path, responses: list[ClosedLoopResponse]) -> Path:
    """Closed-loop magnitude, phase (where coherent) and coherence, bandwidth marked."""
    fig, (magnitude, phase, coherence) = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for response in responses:
        f = response.frequency_hz
        line, = magnitude.semilogx(f, response.magnitude_db, label=response.summary())
        magnitude.axvline(response.bandwidth_hz, color=line.get_color(), ls=":", lw=1)
        coherent = response.coherence >= COHERENT  # the phase of noise unwraps wildly
        phase.semilogx(f[coherent], response.phase_deg[coherent], ".", ms=2,
                       color=line.get_color())
        coherence.semilogx(f, response.coherence, color=line.get_color())
    magnitude.axhline(-3.0, color="grey", lw=0.5)
    magnitude.set_ylabel("gain (dB)")
    magnitude.legend(fontsize=8)
    _label_phase_and_coherence(phase, coherence)
    return _saved(fig, path)


def lowering_figure(path: Path, table: list[LoopAssessment], chosen: float) -> Path:
    """Spectral radius, travel damping and the weakest mode's damping against the factor."""
    factor = np.array([row.factor for row in table])
    fig, (radius, damping) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    radius.plot(factor, [row.spectral_radius for row in table], "o-")
    radius.axhline(1.0, color="red", lw=0.8)
    radius.set_ylabel("spectral radius")
    damping.plot(factor, [row.travel_damping for row in table], "o-", label="travel pair")
    damping.plot(factor, [row.weakest_damping for row in table], "s-",
                 label="weakest mode")
    damping.axhline(1.0, color="grey", lw=0.5)
    damping.axhline(0.0, color="red", lw=0.8)
    damping.set_ylabel("damping ratio")
    damping.set_xlabel("gain reduction factor")
    damping.legend(fontsize=8)
    for axis in (radius, damping):
        axis.axvline(chosen, color="green", ls=":", lw=1)
    return _saved(fig, path)
