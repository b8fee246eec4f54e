"""PNG figures of recorded runs, one per figure of the paper they correspond to.

Figures are drawn on ``matplotlib.figure.Figure`` objects and rendered by Agg, without pyplot:
no global backend or figure state, nothing to close, safe beside other plotting code. Each
function takes ``runs``, a sequence of (label, run) pairs (a run is anything
``metrics.RunArrays.from_record`` accepts), and the output path; it returns the path. All
figures are FIGSIZE_IN at DPI. Long series are thinned to the samples that carry each bucket's
minimum and maximum, so a vibration envelope survives the thinning and a figure stays fast.
"""
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from experiment_runner.analysis.metrics import (
    TRAVEL,
    RunArrays,
    phase_portrait,
    tracking_error_signal,
)
from platform_sim.contract import PITCH, ROLL, YAW, X, Y, Z

FIGSIZE_IN = (8.0, 6.0)
DPI = 100
MAX_PLOT_POINTS = 4000

MM, UM, URAD = 1e3, 1e6, 1e6  # SI -> plotted unit


def _extreme_indices(y, max_points=MAX_PLOT_POINTS):
    """Indices of the first, last, and each bucket's min and max sample, in time order."""
    n = len(y)
    if n <= max_points:
        return np.arange(n)
    buckets = max_points // 2
    width = int(np.ceil(n / buckets))
    padded = np.pad(y, (0, buckets * width - n), mode="edge").reshape(buckets, width)
    offsets = np.arange(buckets) * width
    chosen = np.concatenate([offsets + padded.argmin(axis=1), offsets + padded.argmax(axis=1),
                             [0, n - 1]])
    return np.unique(np.minimum(chosen, n - 1))


def _line(ax, t, y, **style):
    keep = _extreme_indices(y)
    return ax.plot(t[keep], y[keep], linewidth=1.0, **style)[0]


def _new_figure(rows, title, *, columns=1):
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, columns, squeeze=False)
    fig.suptitle(title)
    return fig, axes.ravel()


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _arrays(runs):
    return [(label, RunArrays.from_record(run)) for label, run in runs]


def _time_series(runs, path, title, panels) -> Path:
    """One panel per (ylabel, function of RunArrays -> values), all runs overlaid."""
    fig, axes = _new_figure(len(panels), title)
    for label, run in _arrays(runs):
        for ax, (_, values) in zip(axes, panels, strict=True):
            _line(ax, run.t_s, values(run), label=label)
    for ax, (ylabel, _) in zip(axes, panels, strict=True):
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def plot_centroid(runs: Sequence, path, *, paper_figure="Figs. 6-8") -> Path:
    """Centroid displacement in x, y and z vs time (paper Figs. 6-8 for the SMC, 18 for PDF)."""
    return _time_series(runs, path, f"Centroid vs time in x, y, z (paper {paper_figure})", [
        ("x (µm)", lambda run: UM * run.position[:, X]),
        ("y, travel (mm)", lambda run: MM * run.position[:, Y]),
        ("z (µm)", lambda run: UM * run.position[:, Z]),
    ])


def plot_angles(runs: Sequence, path, *, paper_figure="Fig. 9") -> Path:
    """Rotations about x, y and z vs time (paper Fig. 9 for the SMC, 19 for PDF)."""
    return _time_series(runs, path, f"Angle displacement vs time (paper {paper_figure})", [
        ("roll, about x (µrad)", lambda run: URAD * run.position[:, ROLL]),
        ("pitch, about y (µrad)", lambda run: URAD * run.position[:, PITCH]),
        ("yaw, about z (µrad)", lambda run: URAD * run.position[:, YAW]),
    ])


def _travel_error_and_rate(run: RunArrays):
    """Travel error and its rate against the reference (or the final position without one)."""
    if run.reference is None:
        return phase_portrait(run.t_s, run.position[:, Y], run.position[-1, Y],
                              velocity=run.velocity[:, Y])
    target = run.reference.position_at(run.t_s, TRAVEL)
    error, _ = phase_portrait(run.t_s, run.position[:, Y], target)
    return error, run.velocity[:, Y] - run.reference.velocity_at(run.t_s, TRAVEL)


def plot_phase_portraits(runs: Sequence, path, *, paper_figure="Fig. 10") -> Path:
    """Travel error rate vs travel error (paper Figs. 10, 15, 16); the right panel zooms on
    the final quarter of each record, where a sustained vibration circles the equilibrium."""
    fig, (whole, zoom) = _new_figure(1, f"Phase portrait of the travel (paper {paper_figure})",
                                     columns=2)
    for label, run in _arrays(runs):
        error, rate = _travel_error_and_rate(run)
        stride = max(1, len(error) // MAX_PLOT_POINTS)
        whole.plot(MM * error[::stride], MM * rate[::stride], linewidth=1.0, label=label)
        final = run.t_s >= run.t_s[-1] - 0.25 * (run.t_s[-1] - run.t_s[0])
        zoom.plot(UM * error[final][::stride], UM * rate[final][::stride], linewidth=0.8,
                  label=label)
    whole.set(xlabel="travel error (mm)", ylabel="travel error rate (mm/s)",
              title="whole record")
    zoom.set(xlabel="travel error (µm)", ylabel="travel error rate (µm/s)",
             title="final quarter of the record")
    for ax in (whole, zoom):
        ax.grid(True, alpha=0.3)
    whole.legend(loc="best", fontsize="small")
    return _save(fig, path)


def _travel_overlay(runs, path, title) -> Path:
    """Travel of each run vs time, its reference dashed in the same colour."""
    fig, (ax,) = _new_figure(1, title)
    for label, run in _arrays(runs):
        line = _line(ax, run.t_s, MM * run.position[:, Y], label=label)
        if run.reference is not None:
            _line(ax, run.reference.t_s, MM * run.reference.position[:, TRAVEL],
                  drawstyle="steps-post", linestyle="--", color=line.get_color(),
                  label=f"{label}: reference")
    ax.set(xlabel="time (s)", ylabel="travel y (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def plot_step_responses(runs: Sequence, path, *, paper_figure="Fig. 17") -> Path:
    """Travel step responses with their references (paper Fig. 17)."""
    return _travel_overlay(runs, path, f"Step response (paper {paper_figure})")


def plot_loading_comparison(runs: Sequence, path) -> Path:
    """The SMC's travel with different payloads (paper Fig. 11)."""
    return _travel_overlay(runs, path, "Displacement vs time, adjusted loading (paper Fig. 11)")


def plot_gain_comparison(runs: Sequence, path) -> Path:
    """The SMC's travel with different gains K1 (paper Fig. 12)."""
    return _travel_overlay(runs, path, "Displacement vs time, different gains (paper Fig. 12)")


def force_spectrum(t_s: np.ndarray, force_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum (N per bin, Hann window, mean removed) of a force sampled
    at the uniform period of ``t_s``: (frequencies in Hz, amplitudes)."""
    period = float(np.median(np.diff(t_s)))
    window = np.hanning(len(force_n))
    amplitude = 2.0 * np.abs(np.fft.rfft((force_n - force_n.mean()) * window)) / window.sum()
    return np.fft.rfftfreq(len(force_n), period), amplitude


def plot_cyclic_comparison(runs: Sequence, path) -> Path:
    """The cyclic motion of several controllers (paper Fig. 20): each one's tracking error,
    motor 1's force command and that command's spectrum."""
    fig, (error_ax, force_ax, spectrum_ax) = _new_figure(3, "30 mm cyclic motion (paper Fig. 20)")
    for label, run in _arrays(runs):
        if run.reference is not None:
            t, error = tracking_error_signal(run.t_s, run.position[:, Y], run.reference.t_s,
                                             run.reference.position[:, TRAVEL])
            _line(error_ax, t, UM * error, label=label)
        force = run.command_force_n[:, 0]
        _line(force_ax, run.command_t_s, force, label=label)
        if len(force) > 1:
            frequency, amplitude = force_spectrum(run.command_t_s, force)
            spectrum_ax.loglog(frequency[1:], np.maximum(amplitude[1:], 1e-9), linewidth=0.8,
                               label=label)
    error_ax.set(ylabel="travel error (µm)")
    error_ax.set_yscale("symlog", linthresh=10.0)
    force_ax.set(xlabel="time (s)", ylabel="motor 1 cmd (N)")
    spectrum_ax.set(xlabel="frequency (Hz)", ylabel="its spectrum (N)")
    for ax in (error_ax, force_ax, spectrum_ax):
        ax.grid(True, alpha=0.3)
    handles, labels = error_ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize="x-small", ncol=2)
    return _save(fig, path)


def plot_model_comparison(runs: Sequence, path) -> Path:
    """Open-loop runs of the analytical and the high-fidelity model from the same initial
    conditions (paper Sec. 6): travel, yaw, and each run's travel minus the first run's."""
    arrays = _arrays(runs)
    _, baseline = arrays[0]
    fig, (travel_ax, yaw_ax, difference_ax) = _new_figure(
        3, "Analytical vs high-fidelity model, open loop (paper Sec. 6)")
    for label, run in arrays:
        _line(travel_ax, run.t_s, MM * run.position[:, Y], label=label)
        _line(yaw_ax, run.t_s, URAD * run.position[:, YAW], label=label)
        difference = run.position[:, Y] - np.interp(run.t_s, baseline.t_s,
                                                    baseline.position[:, Y])
        _line(difference_ax, run.t_s, UM * difference, label=f"{label} - {arrays[0][0]}")
    travel_ax.set(ylabel="travel y (mm)")
    yaw_ax.set(ylabel="yaw (µrad)")
    difference_ax.set(xlabel="time (s)", ylabel="travel difference (µm)")
    for ax in (travel_ax, yaw_ax, difference_ax):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return _save(fig, path)
