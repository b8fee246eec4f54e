"""Identification of the analytical model from a run: what a bag of a real machine would hold.

Inputs are the two scale positions, the motor force commands and the injected test signal
(regenerated from the configuration the bag carries); the drive model (current-loop lag,
computation delay, force limit) and the geometry (motor offsets d1, d2, bearing-block layout,
plate aspect ratio and density, gravity) are taken as known, as a servo engineer knows the
drive's settings and the CAD. Nothing else of the plant is read.

Parameters, by least squares on the analytical model's equations (paper eq. 8)::

    F1 + F2          = m a + b v + c sgn(v) - k_r |xi| sgn(v)          (c = W mu_s)
    -d1 F1 + d2 F2   = Iz alpha + c_w w - k_e xi - k_m |xi| sgn(v)

with ``y = (d2 y1 + d1 y2) / (d1 + d2)``, ``xi = (y2 - y1) / (d1 + d2)`` from the scales. The
yaw damping c_w is not in the analytical model; it is estimated (and reported) so that the
bearings' damping of the realistic plant does not bias Iz and k_e.

Sampled data make three things matter at the 0.1 % level:

- the equations are taken as triangle-weighted means over ``[t_(k-1), t_(k+1)]``: the second
  difference of the positions is exactly the mean of the acceleration, the mean of the force
  is exact from the drive model (``drive_forces``: the force is a lagged staircase, which no
  sampling of it represents), the smooth terms' means are exact for band-limited motion
  (``spectral_terms``), the friction terms' are computed on a finer grid
  (``triangle_means_of_friction``);
- every term passes the same band-limiting filter, so the filtered equation still holds;
- noise on the scales enters the regressors (errors in variables: least squares would shrink
  Iz and k_e by the noise-to-signal power, 13 % at a 1 um quantum), so the estimates are
  instrumental variables: the force replaces the travel's acceleration, and a yaw simulated
  from the force with the previous estimate replaces the measured yaw
  (``YAW_INSTRUMENT_ITERATIONS``); the instruments carry no scale noise.

Uncertainties are the Newey-West (HAC) covariance of the estimate, because the residuals of
filtered, oversampled signals are strongly correlated and the textbook
``sigma^2 (Phi^T Phi)^-1`` would understate them by about the ratio of the sampling rate to the
band. They are statistical: the realistic plant's dynamics beyond the analytical model (its
modes, the rails' friction) bias the estimates by more than they show.

Frequency responses: the joint input-output estimator ``P = S_ey / S_eu`` against the injected
signal e (each an H1 estimate by ``scipy.signal.csd``), unbiased in closed loop, where
``S_yy`` of the output alone would mix the plant with the controller; with the coherence of
the output with e.
"""
import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy import signal

from experiment_runner.bag.reader import RunRecord
from experiment_runner.design.reduction import sampled_plant
from experiment_runner.experiment import Experiment
from platform_sim import contract
from platform_sim.config import PlantConfig
from platform_sim.model.high_fidelity import JOINT_COORDINATE, HighFidelityPlatform
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from servo_controller.laws.excitation import Excitation, ExcitationSignal

TRAVEL_PARAMETERS = ("mass_kg", "air_damping_n_s_m", "coulomb_force_n", "k_r")
YAW_PARAMETERS = ("yaw_inertia_kg_m2", "yaw_damping_n_m_s_rad", "k_e", "k_m")
YAW_INSTRUMENT_ITERATIONS = 2
"""Refinements of the yaw instruments: each simulates the yaw with the previous estimate."""
FRICTION_GRID = 16
"""Sub-samples per period on which the friction terms are averaged
(``triangle_means_of_friction``): a reversal is placed to 1/16 of a period."""
TRAVEL_BAND_HZ = 50.0
"""Default travel band: well below the realistic plant's first modes seen in the travel (the
roll mode through the scales' Abbe offset near 300 Hz, the structural mode near 600 Hz), whose
dynamics the rigid travel equation lacks; inertia dominates far below 50 Hz already."""
TRANSITION_RATIO = 2.0
"""The band-limiting filter is flat to the band edge f_b and falls to zero at this times f_b
(raised cosine, capped at Nyquist): a smooth response, so its impulse response (and the edge
effects of the circular filtering) decays within a few periods of f_b."""
HAC_LAG_PERIODS = 4.0
"""Newey-West lag window: this many periods of the band edge (the residuals' correlation
time is about one period of the band edge)."""
EDGE_PERIODS = 20.0
"""Samples within this many periods of the band edge of either end of the record are left
out of the fit (the circular filter's wrap-around)."""


GEOMETRY_FIELDS = ("d1_m", "d2_m", "block_half_span_x_m", "block_half_span_y_m",
                   "block_centre_offset_x_m", "block_centre_offset_y_m", "plate_length_x_m",
                   "plate_length_y_m", "plate_density_kg_m3", "gravity_m_s2")
"""What identification takes as known (the CAD and the site): the motors' and blocks'
positions, the plate's aspect ratio and density (for the equivalent plate of the design
model), gravity."""


def geometry_only(platform: PlatformParameters) -> PlatformParameters:
    """The defaults with ``platform``'s geometry: nothing of its mass, stiffness or friction."""
    return dataclasses.replace(PlatformParameters(), **{
        name: getattr(platform, name) for name in GEOMETRY_FIELDS})


@dataclass(frozen=True)
class Estimate:
    """One identified parameter with its standard uncertainty (1 sigma)."""

    value: float
    sigma: float
    unit: str

    @property
    def identifiable(self) -> bool:
        """False where the uncertainty exceeds the value: the data do not determine it."""
        return bool(self.sigma < abs(self.value))

    def text(self) -> str:
        flag = "" if self.identifiable else "  (unidentifiable: sigma > |value|)"
        return f"{self.value:.6g} +- {self.sigma:.3g} {self.unit}{flag}"


@dataclass(frozen=True)
class RunData:
    """The samples identification works on: one row per control period.

    Attributes
    ----------
    period_s : float
    scales_m : (N, 2) scale positions y1, y2 (m)
    command_n : (N, 2) the force commands, clipped to the force limit (N)
    force_n : (N, 2) the motor forces at the sample instants (N)
    mean_force_n : (N, 2) their triangle-weighted means over ``[t_(k-1), t_(k+1)]``
        (``drive_forces``; row 0 is the mean over ``[t_0, t_1]`` only, unused)
    injected : (N, 2) the injected signal's common and differential parts at the samples
    excitation : Excitation
    """

    period_s: float
    scales_m: np.ndarray
    command_n: np.ndarray
    force_n: np.ndarray
    mean_force_n: np.ndarray
    injected: np.ndarray
    excitation: Excitation

    def with_noise(self, scale_noise_m: float, resolution_m: float, seed: int = 0) -> "RunData":
        """The same run seen through noisier scales: white noise, then a coarser quantum."""
        noisy = self.scales_m + np.random.default_rng(seed).normal(
            scale=scale_noise_m, size=self.scales_m.shape)
        if resolution_m > 0.0:
            noisy = np.round(noisy / resolution_m) * resolution_m
        return dataclasses.replace(self, scales_m=noisy)


def _piece_map(time_constant_s: float, length_s: float) -> np.ndarray:
    """Exact map of ``[F, G, H, u]`` over a piece of constant u: F' = (u - F)/tau, G' = F,
    H' = G."""
    rate = 1.0 / time_constant_s
    generator = np.array([[-rate, 0.0, 0.0, rate], [1.0, 0.0, 0.0, 0.0],
                          [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    return scipy.linalg.expm(generator * length_s)


def drive_forces(command_n: np.ndarray, drive: DriveParameters,
                 period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The motor forces for the clipped commands (N, 2), from rest: at the samples, and their
    means.

    Notes
    -----
    Command k (answering sample k, already clipped to the force limit) acts from
    ``t_k + delta`` (delta the computation delay) to ``t_(k+1) + delta``, through the current
    loop ``tau F' = u - F``. With ``delta = m T + r`` (``DriveParameters.split_delay``) the
    commands acting in period k are ``a_(k-1)`` until ``t_k + r``, then ``a_k``, with
    ``a_k = u_(k-m)`` (zero before the first command).
    Over period k, with ``G = int F``, ``H = int G`` from ``t_k``, the two pieces' exact maps
    give F(t_(k+1)) and ``G_k = G(T)``, ``H_k = H(T)`` as linear combinations of
    ``F(t_k), a_(k-1), a_k``. The triangle-weighted mean over ``[t_(k-1), t_(k+1)]``,
    ``(1/T^2) int (T - |s|) F(t_k + s) ds``, is ``(H_k + T G_(k-1) - H_(k-1)) / T^2``: it is
    what the second difference of the position integrates, exactly, whatever happens between
    the samples (the force is a lagged staircase, far from band-limited).
    """
    tau = drive.current_loop_time_constant_s
    delay_periods, switch_s = drive.split_delay(period_s)
    period_map = _piece_map(tau, period_s - switch_s) @ _piece_map(tau, switch_s)
    # columns: the response of [F, G, H] at t_(k+1) to F(t_k), a_(k-1), a_k
    coefficients = np.column_stack([
        period_map[:3, 0],
        (_piece_map(tau, period_s - switch_s)[:3, :3] @ _piece_map(tau, switch_s)[:3, 3]),
        _piece_map(tau, period_s - switch_s)[:3, 3]])
    acting = np.vstack([np.zeros((delay_periods, 2)), command_n])[:len(command_n)]
    previous = np.vstack([np.zeros((1, 2)), acting[:-1]])
    a, b1, b0 = coefficients[0]
    at_samples = signal.lfilter([0.0, b0, b1], [1.0, -a], acting, axis=0)
    integrals = [coefficients[row, 0] * at_samples + coefficients[row, 1] * previous
                 + coefficients[row, 2] * acting for row in (1, 2)]
    g_k, h_k = integrals
    mean = h_k.copy()
    mean[1:] += period_s * g_k[:-1] - h_k[:-1]
    return at_samples, mean / period_s ** 2


def _unique_stamps(time_ns: np.ndarray) -> np.ndarray:
    """Indices of the first occurrence of each stamp (the plant re-sends step 0 at start-up)."""
    return np.unique(time_ns, return_index=True)[1]


def run_data(record: RunRecord, drive: DriveParameters | None = None,
             excitation: Excitation | None = None) -> RunData:
    """The samples of a recorded run (a bag's ``load_run`` or ``run_in_process``).

    ``drive`` and ``excitation`` default to those of the configuration the run carries. The
    forces are reconstructed from the commands through the drive model (``drive_forces``).
    """
    experiment = (Experiment.from_dict(record.configuration["experiment"])
                  if "experiment" in record.configuration else None)
    if drive is None or excitation is None:
        if experiment is None:
            raise ValueError("the run carries no configuration: give the drive model and the"
                             " excitation explicitly")
        drive = drive or experiment.plant.drive
        excitation = excitation or experiment.controller_config().excitation
    if not excitation.is_active:
        raise ValueError("the run has no injected excitation (excitation.kind 'none' or zero"
                         " amplitude): nothing to identify against")
    if excitation.injection != "force":
        raise ValueError(f"excitation.injection: {excitation.injection!r}; identification"
                         f" needs an excitation of the force command")
    states = _unique_stamps(record.state_time_ns)
    time_ns = record.state_time_ns[states]
    steps = np.diff(time_ns)
    if steps.size == 0 or np.any(steps != steps[0]):
        raise ValueError("the run's state stamps are not equally spaced: gaps in the record")
    commands = _unique_stamps(record.command_time_ns)
    command_at = dict(zip(record.command_time_ns[commands].tolist(), commands.tolist(),
                          strict=True))
    answered = [k for k, t in enumerate(time_ns.tolist()) if t in command_at]
    if len(answered) < time_ns.size - 1 or answered != list(range(len(answered))):
        raise ValueError("commands missing: every state but the last needs its command")
    time_ns = time_ns[answered]
    period_s = steps[0] * 1e-9
    scales = record.position[states][answered][:, [contract.SCALE_1, contract.SCALE_2]]
    rows = np.array([command_at[t] for t in time_ns.tolist()])
    command = np.clip(record.command_force_n[rows], -drive.force_limit_n, drive.force_limit_n)
    at_samples, mean = drive_forces(command, drive, period_s)
    return RunData(period_s=period_s, scales_m=scales, command_n=command, force_n=at_samples,
                   mean_force_n=mean,
                   injected=ExcitationSignal(excitation).components(time_ns * 1e-9),
                   excitation=excitation)


def band_filter_response(frequency_hz: np.ndarray, band_hz: float, period_s: float
                         ) -> np.ndarray:
    """``L(f)``: 1 up to ``band_hz``, a raised cosine down to 0 at ``TRANSITION_RATIO`` times
    it (capped at Nyquist)."""
    stop = min(TRANSITION_RATIO * band_hz, 0.5 / period_s)
    fall = np.clip((frequency_hz - band_hz) / max(stop - band_hz, 1e-12), 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * fall)


def spectral_terms(x: np.ndarray, period_s: float, band_hz: float) -> dict[str, np.ndarray]:
    """The terms of a sampled motion x that the identification equations need, band-limited.

    Returns
    -------
    dict with ``second_difference`` ``L (x_(k+1) - 2 x_k + x_(k-1)) / T^2`` (the
    triangle-weighted mean of x'' over ``[t_(k-1), t_(k+1)]``, exactly), ``mean`` and
    ``mean_rate``: the triangle-weighted means of x and x' (``L sinc^2(f T)`` and
    ``L j 2 pi f sinc^2(f T)``, exact for a band-limited x).

    Notes
    -----
    By FFT (circular), L of ``band_filter_response``; the line through the first and the last
    sample is removed first and added back (a line's triangle mean is itself, its second
    difference zero), so that the circular extension has no jump.
    """
    n = x.shape[0]
    t = np.arange(n) * period_s
    slope = (x[-1] - x[0]) / t[-1]
    trend = x[0] + slope * t
    frequency = np.fft.rfftfreq(n, period_s)
    band = band_filter_response(frequency, band_hz, period_s)
    triangle = np.sinc(frequency * period_s) ** 2
    spectrum = np.fft.rfft(x - trend)
    multipliers = {
        "second_difference": -(2.0 * np.sin(np.pi * frequency * period_s) / period_s) ** 2,
        "mean": triangle, "mean_rate": 2j * np.pi * frequency * triangle}
    out = {name: np.fft.irfft(spectrum * band * m, n) for name, m in multipliers.items()}
    out["mean"] += trend
    out["mean_rate"] += slope
    return out


def band_limited(x: np.ndarray, period_s: float, band_hz: float) -> np.ndarray:
    """``L x`` (circular, trend removed and restored as in ``spectral_terms``)."""
    n = x.shape[0]
    t = np.arange(n) * period_s
    trend = x[0] + (x[-1] - x[0]) / t[-1] * t
    frequency = np.fft.rfftfreq(n, period_s)
    return np.fft.irfft(np.fft.rfft(x - trend) * band_filter_response(
        frequency, band_hz, period_s), n) + trend


def triangle_means_of_friction(travel: np.ndarray, yaw: np.ndarray, period_s: float
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Triangle-weighted means over ``[t_(k-1), t_(k+1)]`` of ``sgn(v)`` and ``|xi| sgn(v)``.

    Notes
    -----
    The friction terms jump at every reversal and ``|xi|`` kinks at every zero of the yaw: not
    band-limited, so their means cannot be filtered from samples like the smooth terms. The
    travel and the yaw (band-limited) are interpolated onto a grid ``FRICTION_GRID`` times
    finer by zero-padding their spectra, the terms evaluated there, and the triangle weight
    applied by the trapezoidal rule on that grid.
    """
    n, fine = travel.shape[0], FRICTION_GRID
    t = np.arange(n) * period_s

    def interpolated(x: np.ndarray, derivative: bool) -> np.ndarray:
        slope = (x[-1] - x[0]) / t[-1]
        spectrum = np.fft.rfft(x - x[0] - slope * t)
        if derivative:
            spectrum = spectrum * 2j * np.pi * np.fft.rfftfreq(n, period_s)
        values = np.fft.irfft(spectrum, n * fine) * fine
        return values + (slope if derivative else x[0] + slope * np.arange(n * fine)
                         * period_s / fine)

    direction = np.sign(interpolated(travel, True))
    terms = np.column_stack([direction, np.abs(interpolated(yaw, False)) * direction])
    weights = (fine - np.abs(np.arange(-fine, fine + 1))) / fine ** 2
    padded = np.vstack([terms[-fine:], terms, terms[:fine]])  # circular, like the FFT
    means = np.column_stack([np.convolve(padded[:, j], weights, mode="valid")
                             for j in range(2)])[::fine]
    return means[:, 0], means[:, 1]


def newey_west_covariance(regressors: np.ndarray, instruments: np.ndarray,
                          residual: np.ndarray, lags: int) -> np.ndarray:
    """HAC covariance of the instrumental-variable estimate, Bartlett weights over ``lags``.

    ``A^-1 S A^-T`` with ``A = Z^T Phi``, ``S = sum_l w_l sum_k g_k g_(k+l)^T``,
    ``g_k = z_k r_k`` and ``w_l = 1 - |l| / (lags + 1)`` (least squares: Z = Phi).
    """
    scores = instruments * residual[:, None]
    meat = scores.T @ scores
    for lag in range(1, lags + 1):
        cross = scores[:-lag].T @ scores[lag:]
        meat += (1.0 - lag / (lags + 1.0)) * (cross + cross.T)
    bread = np.linalg.inv(instruments.T @ regressors)
    return bread @ meat @ bread.T


@dataclass(frozen=True)
class EquationFit:
    """One least-squares fit: names, estimates, covariance, residual statistics."""

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    residual_rms: float
    target_rms: float
    band_hz: float

    @property
    def sigmas(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


def _fit(names: tuple[str, ...], columns: list[np.ndarray], target: np.ndarray,
         keep: np.ndarray, period_s: float, band_hz: float,
         instruments: list[np.ndarray] | None = None) -> EquationFit:
    """``Z^T (target - Phi theta) = 0`` on the kept samples (Z = Phi: least squares)."""
    phi = np.column_stack(columns)[keep]
    z = phi if instruments is None else np.column_stack(instruments)[keep]
    rhs = target[keep]
    scale = np.sqrt(np.mean(phi ** 2, axis=0))  # column scaling: Iz and k_e differ by 1e6
    z_scale = np.sqrt(np.mean(z ** 2, axis=0))
    theta = np.linalg.solve((z / z_scale).T @ (phi / scale), (z / z_scale).T @ rhs)
    residual = rhs - (phi / scale) @ theta
    lags = max(1, round(HAC_LAG_PERIODS / (band_hz * period_s)))
    covariance = newey_west_covariance(phi / scale, z / z_scale, residual, lags) / np.outer(
        scale, scale)
    return EquationFit(names, theta / scale, covariance, float(np.sqrt(np.mean(residual ** 2))),
                       float(np.sqrt(np.mean(rhs ** 2))), band_hz)


def yaw_response(moment: np.ndarray, period_s: float, inertia: float, damping: float,
                 stiffness: float) -> np.ndarray:
    """The yaw ``Iz xi'' + c_w xi' - k_e xi = M`` driven by the sampled moment (FFT, steady
    state, the moment's line removed): the noise-free yaw of an instrument."""
    n = moment.shape[0]
    trend = np.linspace(moment[0], moment[-1], n)
    s = 2j * np.pi * np.fft.rfftfreq(n, period_s)
    return np.fft.irfft(np.fft.rfft(moment - trend) / (inertia * s ** 2 + damping * s
                                                        - stiffness), n)


def travel_and_yaw(scales_m: np.ndarray, d1_m: float, d2_m: float) -> np.ndarray:
    """(N, 2) centroid travel y and yaw xi from the two scales."""
    span = d1_m + d2_m
    y1, y2 = scales_m[:, 0], scales_m[:, 1]
    return np.column_stack([(d2_m * y1 + d1_m * y2) / span, (y2 - y1) / span])


def travel_force_and_moment(force_n: np.ndarray, d1_m: float, d2_m: float) -> np.ndarray:
    """(N, 2) total travel force F1 + F2 and yaw moment -d1 F1 + d2 F2."""
    return np.column_stack([force_n[:, 0] + force_n[:, 1],
                            -d1_m * force_n[:, 0] + d2_m * force_n[:, 1]])


@dataclass(frozen=True)
class PlantIdentification:
    """The identified analytical model, its fits and how to turn it into a design model."""

    estimates: dict[str, Estimate]
    travel_fit: EquationFit
    yaw_fit: EquationFit
    geometry: PlatformParameters

    def __getitem__(self, name: str) -> Estimate:
        return self.estimates[name]

    def design_model(self) -> PlatformParameters:
        """``geometry`` with the identified m, Iz, b, mu_s and k_t (the design model).

        Notes
        -----
        PlatformParameters derives m and Iz from a uniform plate, so the identified pair is
        written as the equivalent plate of the geometry's aspect ratio a/b and density:
        ``(a^2 + b^2) / 12 = Iz / m`` fixes a and b, the thickness makes ``rho a b t = m``
        (payload 0). ``k_t = -k_e / sum y_i^2`` on the geometry's block layout; k_r and k_m
        follow from k_t, mu_s and the layout (identified separately only as a check).
        Negative estimates of b and mu_s (noise around zero) become 0.
        """
        g = self.geometry
        m, iz = self["mass_kg"].value, self["yaw_inertia_kg_m2"].value
        aspect = g.plate_length_x_m / g.plate_length_y_m
        length_y = np.sqrt(12.0 * iz / m / (1.0 + aspect ** 2))
        length_x = aspect * length_y
        thickness = m / (g.plate_density_kg_m3 * length_x * length_y)
        block_y = g.block_positions_m[:, 1]
        return dataclasses.replace(
            g, plate_length_x_m=float(length_x), plate_length_y_m=float(length_y),
            plate_thickness_m=float(thickness), payload_mass_kg=0.0,
            lateral_stiffness_n_m=float(-self["k_e"].value / np.sum(block_y ** 2)),
            mu_s=max(0.0, self["mu_s"].value),
            air_damping_n_s_m=max(0.0, self["air_damping_n_s_m"].value))

    def to_dict(self) -> dict:
        """The estimates and fit statistics as plain data (the identification's JSON)."""
        return {
            "estimates": {name: {"value": e.value, "sigma": e.sigma, "unit": e.unit,
                                 "identifiable": e.identifiable}
                          for name, e in self.estimates.items()},
            "fits": {label: {"band_hz": fit.band_hz, "residual_rms": fit.residual_rms,
                             "target_rms": fit.target_rms}
                     for label, fit in (("travel", self.travel_fit), ("yaw", self.yaw_fit))}}

    def report(self, reference: dict[str, float] | None = None) -> str:
        """The estimates (and, if given, the true values they should recover)."""
        lines = ["Identified analytical model"]
        for name, estimate in self.estimates.items():
            line = f"  {name:22s} {estimate.text()}"
            if reference is not None and name in reference:
                truth = reference[name]
                error = (estimate.value - truth) / truth if truth else np.nan
                line += f"   (true {truth:.6g}, error {100 * error:+.3g} %)"
            lines.append(line)
        for label, fit in (("travel", self.travel_fit), ("yaw", self.yaw_fit)):
            lines.append(f"  {label} fit: band {fit.band_hz:g} Hz, residual"
                         f" {fit.residual_rms:.3g} of {fit.target_rms:.3g} rms")
        return "\n".join(lines)


def default_bands_hz(data: RunData) -> tuple[float, float]:
    """(travel, yaw) band edges: the excitation's top frequency, capped so that the filter
    ends below Nyquist; the travel's also at ``TRAVEL_BAND_HZ``."""
    top = min(data.excitation.f1_hz, 0.5 / data.period_s / TRANSITION_RATIO)
    return min(top, TRAVEL_BAND_HZ), top


def identify_plant(data: RunData, geometry: PlatformParameters,
                   bands_hz: tuple[float, float] | None = None) -> PlantIdentification:
    """The analytical model's parameters with their uncertainties (module docstring).

    ``geometry`` supplies d1, d2, the block layout, the plate's aspect ratio and density and
    gravity, nothing else. ``bands_hz`` (travel, yaw): band edges of the fits (default
    ``default_bands_hz``); the travel band is best kept below the structural modes that the
    rigid travel equation does not have.
    """
    if data.excitation.parts != (0, 1):
        raise ValueError(f"excitation.mode: {data.excitation.mode!r} excites only one of"
                         f" travel and yaw; identification needs 'sequential' or 'both'")
    travel_band, yaw_band = bands_hz or default_bands_hz(data)
    d1, d2 = geometry.d1_m, geometry.d2_m
    period = data.period_s
    motion = travel_and_yaw(data.scales_m, d1, d2)
    n = motion.shape[0]
    edge = round(EDGE_PERIODS / (min(travel_band, yaw_band) * period))
    time_s = np.arange(n) * period
    keep_travel, keep_yaw = (
        (time_s >= start) & (time_s <= end) & (np.arange(n) >= edge) & (np.arange(n) < n - edge)
        for start, end in (data.excitation.part_window_s(part) for part in (0, 1)))
    if min(keep_travel.sum(), keep_yaw.sum()) < 4 * edge:
        raise ValueError(f"the run is too short for the bands: {n} samples, {edge} lost at"
                         f" each end")

    travel_terms = spectral_terms(motion[:, 0], period, travel_band)
    yaw_terms = spectral_terms(motion[:, 1], period, yaw_band)
    direction, coupling = triangle_means_of_friction(motion[:, 0], motion[:, 1], period)
    mean_loads = travel_force_and_moment(data.mean_force_n, d1, d2)
    travel_columns = [travel_terms["second_difference"], travel_terms["mean_rate"],
                      band_limited(direction, period, travel_band),
                      band_limited(-coupling, period, travel_band)]
    force_sum = band_limited(mean_loads[:, 0], period, travel_band)
    travel = _fit(TRAVEL_PARAMETERS, travel_columns, force_sum, keep_travel, period,
                  travel_band, instruments=[force_sum] + travel_columns[1:])

    yaw_coupling = band_limited(-coupling, period, yaw_band)
    yaw_columns = [yaw_terms["second_difference"], yaw_terms["mean_rate"], -yaw_terms["mean"],
                   yaw_coupling]
    yaw_target = band_limited(mean_loads[:, 1], period, yaw_band)
    yaw = _fit(YAW_PARAMETERS, yaw_columns, yaw_target, keep_yaw, period, yaw_band)
    moment = travel_force_and_moment(data.force_n, d1, d2)[:, 1]
    for _ in range(YAW_INSTRUMENT_ITERATIONS):
        inertia, damping, stiffness, _ = yaw.values
        if not (inertia > 0.0 and stiffness < 0.0):
            raise ValueError(f"the yaw is not identifiable from this run (Iz = {inertia:.3g},"
                             f" k_e = {stiffness:.3g}): excite it differentially")
        predicted = spectral_terms(yaw_response(moment, period, inertia, damping, stiffness),
                                   period, yaw_band)
        yaw = _fit(YAW_PARAMETERS, yaw_columns, yaw_target, keep_yaw, period, yaw_band,
                   instruments=[predicted["second_difference"], predicted["mean_rate"],
                                -predicted["mean"], yaw_coupling])

    units = {"mass_kg": "kg", "air_damping_n_s_m": "N s/m", "coulomb_force_n": "N",
             "k_r": "N/rad", "yaw_inertia_kg_m2": "kg m^2", "yaw_damping_n_m_s_rad": "N m s/rad",
             "k_e": "N m/rad", "k_m": "N m/rad"}
    estimates = {}
    for fit in (travel, yaw):
        for name, value, sigma in zip(fit.names, fit.values, fit.sigmas, strict=True):
            estimates[name] = Estimate(float(value), float(sigma), units[name])
    # mu_s = c / (m g), its variance by the delta method with the (m, c) covariance
    m, c = travel.values[0], travel.values[2]
    gradient = np.array([-c / m ** 2, 1.0 / m]) / geometry.gravity_m_s2
    mu_variance = gradient @ travel.covariance[np.ix_([0, 2], [0, 2])] @ gradient
    estimates["mu_s"] = Estimate(float(c / (m * geometry.gravity_m_s2)),
                                 float(np.sqrt(mu_variance)), "")
    return PlantIdentification(estimates, travel, yaw, geometry)


def effective_yaw_stiffness(model: HighFidelityPlatform) -> float:
    """The high-fidelity model's static yaw stiffness as k_e (N m/rad, < 0).

    A static yaw moment with every other elastic coordinate free to settle:
    ``k_e = -1 / (K_s^-1)[yaw, yaw]``, K_s the stiffness matrix without the free travel.
    """
    stiffness = model.stiffness_matrix
    elastic = [i for i in range(model.n_dof) if i != JOINT_COORDINATE["platform_y"]]
    compliance = np.linalg.inv(stiffness[np.ix_(elastic, elastic)])
    yaw = elastic.index(JOINT_COORDINATE["platform_yaw"])
    return float(-1.0 / compliance[yaw, yaw])


def true_parameters(platform: PlatformParameters, fidelity: str) -> dict[str, float]:
    """What identification should recover from a plant run with ``platform``.

    For the high-fidelity model k_e is its effective yaw stiffness (``effective_yaw_stiffness``)
    and the yaw damping its blocks' lateral damping on the yaw, ``c_l sum y_i^2``; the
    analytical model has no yaw damping.
    """
    y = platform.block_positions_m[:, 1]
    high_fidelity = fidelity == "high_fidelity"
    return {
        "mass_kg": platform.mass_kg, "air_damping_n_s_m": platform.air_damping_n_s_m,
        "coulomb_force_n": platform.weight_n * platform.mu_s, "k_r": platform.k_r,
        "yaw_inertia_kg_m2": platform.yaw_inertia_kg_m2,
        "yaw_damping_n_m_s_rad": (platform.lateral_damping_n_s_m * float(np.sum(y ** 2))
                                  if high_fidelity else 0.0),
        "k_e": (effective_yaw_stiffness(HighFidelityPlatform(platform)) if high_fidelity
                else platform.k_e),
        "k_m": platform.k_m, "mu_s": platform.mu_s,
    }


# -- frequency responses ---------------------------------------------------------------------

CHANNELS = {"travel": ("m/N", 0), "yaw": ("rad/(N m)", 1)}
"""Channel -> (unit, part): travel F1 + F2 -> y on the common part, yaw -d1 F1 + d2 F2 -> xi
on the differential part."""


@dataclass(frozen=True)
class FrequencyResponse:
    """A frequency response estimate on the lines where the test signal has power."""

    channel: str
    frequency_hz: np.ndarray
    response: np.ndarray  # complex
    coherence: np.ndarray
    unit: str

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.response)))


def joint_frequency_response(instrument: np.ndarray, inputs: np.ndarray, output: np.ndarray,
                             period_s: float, excitation: Excitation,
                             channel: str, unit: str) -> FrequencyResponse:
    """``P = S_ey / S_eu`` and the coherence ``|S_ey|^2 / (S_ee S_yy)``, by Welch averaging.

    Segments: for a multisine one period each, rectangular window, from its second period on
    (the first holds the loop's transient), at the multisine's lines; for a chirp one second
    (or a quarter of the sweep if shorter) with a Hann window and half overlap, at the bins
    where the instrument's power is above 1e-6 of its peak.
    """
    fs = 1.0 / period_s
    start_s, end_s = excitation.part_window_s(CHANNELS[channel][1])
    if excitation.kind == "multisine":
        per_period = round(excitation.multisine_period_s / period_s)
        first = round((start_s + excitation.ramp_s) / period_s) + per_period
        last = round((end_s - excitation.ramp_s) / period_s)
        periods = (last - first) // per_period
        if periods < 2:
            raise ValueError("the multisine holds fewer than two whole periods after its"
                             " first: no averaging, no coherence")
        window = slice(first, first + periods * per_period)
        options = {"window": "boxcar", "nperseg": per_period, "noverlap": 0}
    else:
        window = slice(round(start_s / period_s), round(end_s / period_s))
        segment = min(round(fs), max(16, round(excitation.part_duration_s * fs / 4)))
        options = {"window": "hann", "nperseg": segment, "noverlap": segment // 2}
    e, u, y = instrument[window], inputs[window], output[window]
    frequency, s_ee = signal.welch(e, fs, **options)
    _, s_eu = signal.csd(e, u, fs, **options)
    _, s_ey = signal.csd(e, y, fs, **options)
    _, s_yy = signal.welch(y, fs, **options)
    if excitation.kind == "multisine":
        lines = np.round(frequency * excitation.multisine_period_s)
        excited = np.isin(lines, np.round(excitation_lines(excitation, channel)
                                          * excitation.multisine_period_s))
    else:
        excited = s_ee > 1e-6 * s_ee.max()
    excited &= frequency > 0.0
    return FrequencyResponse(channel, frequency[excited], s_ey[excited] / s_eu[excited],
                             np.abs(s_ey[excited]) ** 2 / (s_ee[excited] * s_yy[excited]),
                             unit)


def excitation_lines(excitation: Excitation, channel: str) -> np.ndarray:
    """The multisine lines (Hz) that carry the channel's part (c for travel, d for yaw)."""
    return ExcitationSignal(excitation).part_lines_hz(CHANNELS[channel][1])


def plant_frequency_responses(data: RunData, geometry: PlatformParameters
                              ) -> dict[str, FrequencyResponse]:
    """The travel and yaw responses, force command to scale position, for the parts the run
    excited (``model_frequency_response`` is the model's counterpart)."""
    motion = travel_and_yaw(data.scales_m, geometry.d1_m, geometry.d2_m)
    loads = travel_force_and_moment(data.command_n, geometry.d1_m, geometry.d2_m)
    out = {}
    for channel in (("travel", "yaw")[part] for part in data.excitation.parts):
        unit, column = CHANNELS[channel]
        out[channel] = joint_frequency_response(
            data.injected[:, column], loads[:, column], motion[:, column], data.period_s,
            data.excitation, channel, unit)
    return out


def model_frequency_response(plant: PlantConfig, frequency_hz: np.ndarray,
                             channel: str) -> np.ndarray:
    """The model's response of ``channel``, command to scales, sampled as the run was.

    The exact discretisation of ``plant`` at its period (sample-and-hold, computation delay,
    current loop; ``reduction.sampled_plant``), friction off: what the bag's estimate
    estimates. The travel channel splits F1 + F2 equally, the yaw channel puts
    ``+-M / (d1 + d2)`` on the motors; outputs as ``travel_and_yaw``.
    """
    d1, d2 = plant.platform.d1_m, plant.platform.d2_m
    span = d1 + d2
    if channel == "travel":
        output, split = np.array([d2, d1]) / span, np.array([0.5, 0.5])
    else:
        output, split = np.array([-1.0, 1.0]) / span, np.array([-1.0, 1.0]) / span
    return output @ sampled_plant(plant).response(frequency_hz) @ split


def resonance_frequencies_hz(frequency_hz: np.ndarray, magnitude: np.ndarray,
                             channel: str, prominence_db: float = 6.0) -> np.ndarray:
    """Resonance peaks (Hz), ascending: of the compliance (yaw) or the accelerance (travel).

    The travel channel's compliance falls as 1/(m w^2) (a free mass); its accelerance
    ``w^2 |P|`` is flat at 1/m and shows the modes as peaks. Each peak is refined by a parabola
    through the log magnitude at it and its neighbours.
    """
    level = magnitude * ((2.0 * np.pi * frequency_hz) ** 2 if channel == "travel" else 1.0)
    db = 20.0 * np.log10(level)
    peaks, _ = signal.find_peaks(db, prominence=prominence_db)
    refined = []
    for k in peaks:
        if 0 < k < db.size - 1:
            f0, f1, f2 = frequency_hz[k - 1:k + 2]
            curvature = np.polyfit([f0, f1, f2], db[k - 1:k + 2], 2)
            refined.append(-curvature[1] / (2.0 * curvature[0]))
    return np.array(refined)
