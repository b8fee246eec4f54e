"""Reduce the SMC to the FANUC PDF form (paper section 8), then lower its gains.

Reduction: inside its boundary layer the SMC is linear, ``u = -G x`` with
``G = (HB)^-1 (H A + K phi^-1 H)`` (``SmcDesign.layer_gain``). Motor i's PDF loop with the
position loop off (Kpos = 0, kvff = 1) is ``F_i = PK1V_i (r_i - y_i) + PK2V_i v_i`` on its own
scale, i.e. ``C(s) = (PK2V_i s - PK1V_i) / s`` on the velocity (the paper's
``C(s) = (-1290 s - 13800) / s``). Matching the travel columns of G gives::

    PK1V_i = G[i, 0] = m K1 lambda1 / phi1 * d_j / (d1 + d2)
    PK2V_i = -G[i, 1] = -(m lambda1 - b + m K1 / phi1) * d_j / (d1 + d2)     (j the other motor)

(lambda1 = -p1 the travel sliding pole; with sgn(v xi) = 0 inside the layer). The yaw columns
of G cannot be expressed by two single-scale loops; the reduction drops them, and with them
the SMC's cancellation of the bearings' yaw stiffness (notes 3(b)): the per-motor loops add a
restoring yaw stiffness ``sum_i PK1V_i d_i^2`` instead. A commercial drive takes one gain pair
for both motors: the mean.
"""
import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy import optimize, signal

from platform_sim import contract
from platform_sim.config import PlantConfig
from platform_sim.model.analytical import AnalyticalPlatform
from platform_sim.model.high_fidelity import HighFidelityPlatform
from platform_sim.model.integrator import current_loop_augmented
from platform_sim.model.parameters import PlatformParameters
from servo_controller.laws.filters import IDENTITY, discrete_low_pass, discrete_notch
from servo_controller.laws.pdf import PdfParameters
from servo_controller.laws.smc import SmcDesign, SmcParameters, design_smc


@dataclass(frozen=True)
class PdfReduction:
    """The SMC linearised in its boundary layer, as per-motor PDF gains.

    Attributes
    ----------
    pk1v, pk2v : (2,) arrays
        Motor 1's and motor 2's PK1V (N/m) and PK2V (N s/m, negative).
    layer_gain : (2, 4) array
        G of ``u = -G [y, v, xi, w]`` inside the layer.
    dropped_yaw_stiffness : float
        The SMC's restoring yaw stiffness in the layer, ``d2 G[1, 2] - d1 G[0, 2]`` (N m/rad;
        negative: it cancels most of the bearings'), which the reduction drops.
    pdf_yaw_stiffness : float
        What the two PDF loops give instead, ``PK1V_1 d1^2 + PK1V_2 d2^2`` (N m/rad).
    design : SmcDesign
    """

    pk1v: np.ndarray
    pk2v: np.ndarray
    layer_gain: np.ndarray
    dropped_yaw_stiffness: float
    pdf_yaw_stiffness: float
    design: SmcDesign

    @property
    def pk1v_mean(self) -> float:
        return float(np.mean(self.pk1v))

    @property
    def pk2v_mean(self) -> float:
        return float(np.mean(self.pk2v))

    def controller_polynomials(self, motor: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) of ``C(s) = (PK2V s - PK1V) / s``, force per velocity.

        ``motor`` 0 or 1 for that motor's loop, None for the mean gains (what the drive takes).
        """
        pk1v, pk2v = ((self.pk1v_mean, self.pk2v_mean) if motor is None
                      else (float(self.pk1v[motor]), float(self.pk2v[motor])))
        return np.array([pk2v, -pk1v]), np.array([1.0, 0.0])

    def report(self) -> str:
        lines = ["SMC reduced to PDF (linearised in the boundary layer, Kpos = 0)"]
        for label, motor in (("motor 1", 0), ("motor 2", 1), ("mean   ", None)):
            numerator, _ = self.controller_polynomials(motor)
            lines.append(f"  {label}: C(s) = ({numerator[0]:.6g} s {numerator[1]:+.6g}) / s"
                         f"   PK1V = {-numerator[1]:.6g} N/m, PK2V = {numerator[0]:.6g} N s/m")
        lines.append(f"  dropped: the SMC's yaw stiffness {self.dropped_yaw_stiffness:.6g}"
                     f" N m/rad; the PDF loops add {self.pdf_yaw_stiffness:.6g} N m/rad")
        return "\n".join(lines)


def unlowered_pdf(smc_params: SmcParameters, period_s: float) -> PdfParameters:
    """The PDF of the SMC's mean reduced gains at ``period_s``, on the scales' difference:
    what the gain-lowering study divides."""
    reduction = reduce_smc_to_pdf(smc_params)
    return PdfParameters(pk1v=reduction.pk1v_mean, pk2v=reduction.pk2v_mean,
                         velocity_loop_period_s=period_s, position_loop_period_s=period_s,
                         feedback_source="scales", design_model=smc_params.design_model)


def reduce_smc_to_pdf(smc_params: SmcParameters) -> PdfReduction:
    """Per-motor PK1V / PK2V of the SMC ``smc_params`` on its own design model."""
    model = smc_params.design_model
    design = design_smc(model, smc_params)
    gain = design.layer_gain
    d1, d2 = model.d1_m, model.d2_m
    pk1v, pk2v = gain[:, 0].copy(), -gain[:, 1]
    return PdfReduction(pk1v=pk1v, pk2v=pk2v, layer_gain=gain,
                        dropped_yaw_stiffness=design.control_yaw_stiffness,
                        pdf_yaw_stiffness=float(pk1v[0] * d1 ** 2 + pk1v[1] * d2 ** 2),
                        design=design)


# -- the sampled loop on the high-fidelity model ----------------------------------------------

@dataclass(frozen=True)
class SampledPlant:
    """The linear part of a plant (friction off) between the force commands and the scales.

    ``x_(k+1) = phi x_k + now u_(k-m) + previous u_(k-m-1)``, ``y_k = c x_k``: x the model's
    state with the two current-loop lags, u the commands, y the scales (unquantised); the
    exact discretisation of the sample-and-hold with the computation delay ``m T + r``
    (``DriveParameters.split_delay``: u_(k-m-1) acts for r into the period; one period is
    m = 0, r = T, two are m = 1, r = T). ``delay_periods`` is m.
    """

    phi: np.ndarray
    now: np.ndarray
    previous: np.ndarray
    c: np.ndarray
    period_s: float
    delay_periods: int

    def response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """P(e^(jwT)) from the commands to the scales: (F, 2, 2) complex."""
        identity = np.eye(self.phi.shape[0])
        out = []
        for f in np.atleast_1d(frequency_hz):
            z = np.exp(2j * np.pi * f * self.period_s)
            out.append(self.c @ np.linalg.solve(z * identity - self.phi,
                                                self.now + self.previous / z)
                       / z ** self.delay_periods)
        return np.array(out)


def with_period(plant: PlantConfig, period_s: float) -> PlantConfig:
    """``plant`` run at another control period (the drive's, or a faster excitation's)."""
    return dataclasses.replace(plant, loop=dataclasses.replace(plant.loop, period_s=period_s))


def sampled_plant(plant: PlantConfig, delay_s: float | None = None) -> SampledPlant:
    """The ``SampledPlant`` of ``plant`` at its period (delay default: its drive's; ValueError
    beyond the drive's two periods)."""
    period = plant.loop.period_s
    drive = (plant.drive if delay_s is None
             else dataclasses.replace(plant.drive, computation_delay_s=delay_s))
    delay_periods, switch_s = drive.split_delay(period)
    model = (HighFidelityPlatform(plant.platform) if plant.fidelity == "high_fidelity"
             else AnalyticalPlatform(plant.platform))
    a, b, _, _ = current_loop_augmented(model.linear_plant,
                                        plant.drive.current_loop_time_constant_s)
    n = a.shape[0]
    c = np.hstack([model.linear_plant.output[[contract.SCALE_1, contract.SCALE_2]],
                   np.zeros((2, 2))])

    def hold(length: float) -> tuple[np.ndarray, np.ndarray]:
        """(e^(A h), int_0^h e^(A s) ds B)."""
        block = np.zeros((n + 2, n + 2))
        block[:n, :n], block[:n, n:] = a, b
        exact = scipy.linalg.expm(block * length)
        return exact[:n, :n], exact[:n, n:]

    before, during_before = hold(switch_s)
    after, during_after = hold(period - switch_s)
    return SampledPlant(after @ before, during_after, after @ during_before, c, period,
                        delay_periods)


@dataclass(frozen=True)
class SampledLoop:
    """The PDF servo on the linear part of a plant, sampled at its period (friction off).

    Notes
    -----
    Plant: ``SampledPlant``. Per motor, as ``PdfServo`` with the reference at rest::

        v_k = (y_k - y_(k-1)) / T                       (scale differencing)
        w_k = w_(k-1) - T Kpos y_k                      (w = z + y: the integral action)
        c_k = gamma g (PK1V (w_k - y_k) + PK2V v_k),   u = torque filter and notch of c

    (``z_k = w_k - y_k`` is the velocity-loop integrator; with Kpos = 0, w stays 0 and is left
    out.) ``gamma`` scales the loop gain (gain margins). The closed loop is
    ``X_(k+1) = closed X_k``, ``X = [x, w_(k-1), y_(k-1), u_(k-1), u_(k-2), filter states]``
    (u_(k-2) only for a delay beyond one period: the exact discrete delay, no approximation).
    """

    closed: np.ndarray
    period_s: float
    plant: SampledPlant
    controller: tuple[float, float, float, float]  # g PK1V, g PK2V, Kpos, gamma
    force_filter: tuple[np.ndarray, np.ndarray]  # discrete (b, a)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.closed))))

    @property
    def poles_s(self) -> np.ndarray:
        """Closed-loop poles as s = ln(z) / T (rad/s); poles at z = 0 (delays) left out."""
        z = np.linalg.eigvals(self.closed)
        z = z[np.abs(z) > 1e-9]
        return np.log(z.astype(complex)) / self.period_s

    def controller_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """K(e^(jwT)) per motor, ``c = -K y``, with the force filter: (F,) complex."""
        gain1, gain2, kpos, gamma = self.controller
        z = np.exp(2j * np.pi * frequency_hz * self.period_s)
        difference = 1.0 - 1.0 / z
        k = gamma * (gain1 + gain1 * self.period_s * kpos / difference
                     - gain2 * difference / self.period_s)
        b, a = self.force_filter
        return k * np.polyval(b, z) / np.polyval(a, z)

    def loop_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """L = K P at the plant input (broken at both motors at once): (F, 2, 2)."""
        return self.controller_response(frequency_hz)[:, None, None] * self.plant.response(
            frequency_hz)


def sampled_loop(pdf: PdfParameters, plant: PlantConfig, gain_scale: float = 1.0,
                 delay_s: float | None = None) -> SampledLoop:
    """The ``SampledLoop`` of ``pdf`` on the linear part of ``plant`` at its period.

    ``delay_s`` defaults to ``plant.drive.computation_delay_s``. ValueError for what the linear
    loop does not model: true-state feedback (the drive measures its scales), tandem
    synchronisation, a position loop slower than the velocity loop with Kpos > 0.
    """
    if pdf.feedback_source != "scales":
        raise ValueError("feedback_source: the sampled loop models the drive's scale"
                         " feedback; set 'scales'")
    if pdf.tandem_sync_gain > 0.0:
        raise ValueError("tandem_sync_gain: synchronous control is not in the sampled loop")
    if pdf.position_gain_per_s > 0.0 and pdf.position_loop_ratio != 1:
        raise ValueError("position_loop_period_s: with Kpos > 0 the sampled loop needs the"
                         " position loop at the velocity-loop period")
    period = plant.loop.period_s
    if abs(pdf.velocity_loop_period_s - period) > 1e-9 * period:
        raise ValueError(f"velocity_loop_period_s: {pdf.velocity_loop_period_s} s, but the"
                         f" plant runs at {period} s")
    discrete = sampled_plant(plant, delay_s)
    phi, now, previous, c = discrete.phi, discrete.now, discrete.previous, discrete.c
    n_held = 2 * (1 + discrete.delay_periods)  # u_(k-1), and u_(k-2) beyond one period
    n = phi.shape[0]
    g = pdf.velocity_gain_scale
    gain1, gain2, kpos = g * pdf.pk1v, g * pdf.pk2v, pdf.position_gain_per_s
    filter_b, filter_a = _discrete_force_filter(pdf, period)
    n_w = 2 if kpos > 0.0 else 0
    af, bf, cf, df = (signal.tf2ss(filter_b, filter_a) if filter_a.size > 1 else
                      (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                       np.array([[filter_b[0] / filter_a[0]]])))
    identity2 = np.eye(2)
    af2, bf2, cf2, df2 = (np.kron(identity2, m) for m in (af, bf, cf, df))
    n_f = af2.shape[0]
    size = n + n_w + 2 + n_held + n_f
    ix = np.arange(n)
    iw = n + np.arange(n_w)
    iy = n + n_w + np.arange(2)
    iu = iy + 2
    iu2 = n + n_w + 4 + np.arange(n_held - 2)
    ie = n + n_w + 2 + n_held + np.arange(n_f)

    def rows(**blocks) -> np.ndarray:
        """A (k, size) map from named blocks of X: x, w, y, u (u_(k-1)), u2 (u_(k-2)), e."""
        index = {"x": ix, "w": iw, "y": iy, "u": iu, "u2": iu2, "e": ie}
        height = next(iter(blocks.values())).shape[0]
        out = np.zeros((height, size))
        for name, block in blocks.items():
            out[:, index[name]] += block
        return out

    measured = rows(x=c)                                    # y_k
    rate = (measured - rows(y=identity2)) / period          # v_k
    integral = (rows(w=identity2) - period * kpos * measured if n_w
                else np.zeros((2, size)))                   # w_k
    command = gain_scale * (gain1 * (integral - measured) + gain2 * rate)  # c_k
    force = rows(e=cf2) + df2 @ command                     # u_k
    closed = np.zeros((size, size))
    held = rows(u=identity2)
    if discrete.delay_periods:  # (after the switch, before it): u_(k-1), u_(k-2)
        acting = held, rows(u2=identity2)
        closed[iu2] = held
    else:  # u_k, u_(k-1)
        acting = force, held
    closed[ix] = phi @ rows(x=np.eye(n)) + now @ acting[0] + previous @ acting[1]
    if n_w:
        closed[iw] = integral
    closed[iy] = measured
    closed[iu] = force
    closed[ie] = rows(e=af2) + bf2 @ command
    return SampledLoop(closed=closed, period_s=period, plant=discrete,
                       controller=(gain1, gain2, kpos, gain_scale),
                       force_filter=(filter_b, filter_a))


def _discrete_force_filter(pdf: PdfParameters, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The servo's torque filter and notch in series, discrete (b, a) as ``PdfServo`` runs."""
    b, a = IDENTITY
    if pdf.torque_filter_hz > 0.0:
        lb, la = discrete_low_pass(pdf.torque_filter_hz, period_s)
        b, a = np.polymul(b, lb), np.polymul(a, la)
    if pdf.notch_frequency_hz > 0.0:
        nb, na = discrete_notch(pdf.notch_frequency_hz, pdf.notch_q, pdf.notch_depth_db,
                                period_s)
        b, a = np.polymul(b, nb), np.polymul(a, na)
    return np.atleast_1d(np.asarray(b, dtype=float)), np.atleast_1d(np.asarray(a, dtype=float))


def travel_damping(poles_s: np.ndarray, integral_action: bool) -> tuple[float, np.ndarray]:
    """Damping ratio of the travel's pole pair, and the pair (NaN if it is not a pair).

    The pair is the two poles of smallest |s| (with integral action, after the two slowest:
    the common and the differential integral poles); ``zeta = -(s1 + s2) / (2 sqrt(s1 s2))``,
    which is ``-Re s / |s|`` for a complex pair and above 1 for two real poles (the pair's
    characteristic polynomial ``s^2 + 2 zeta w s + w^2``). At high gain the delay turns the
    fast real pole of the pair into a complex pair of its own: the slowest poles are then a
    real pole and one of another pair, no second-order pair, and zeta is NaN.
    """
    ordered = poles_s[np.argsort(np.abs(poles_s), kind="stable")]
    pair = ordered[2:4] if integral_action else ordered[:2]
    real = np.abs(pair.imag) <= 1e-9 * np.abs(pair)
    conjugate = np.isclose(pair[0], np.conj(pair[1]), rtol=1e-9)
    if not (real.all() or conjugate):
        return float("nan"), pair
    product = (pair[0] * pair[1]).real
    return float(-(pair[0] + pair[1]).real / (2.0 * np.sqrt(product))), pair


def gain_margin(pdf: PdfParameters, plant: PlantConfig, delay_s: float | None = None) -> float:
    """The factor on both loops' gains at which the sampled loop reaches its stability edge.

    > 1: how much more gain a stable loop tolerates; < 1: how much an unstable loop must be
    lowered. Found by bisection of ``spectral_radius(gamma) = 1`` in log gamma.
    """
    def excess(log_gamma: float) -> float:
        return sampled_loop(pdf, plant, float(np.exp(log_gamma)), delay_s).spectral_radius - 1.0

    stable = excess(0.0) < 0.0
    direction = 1.0 if stable else -1.0
    for step in np.arange(1, GAIN_SEARCH_OCTAVES + 1) * np.log(2.0):
        if (excess(direction * step) < 0.0) != stable:
            low, high = sorted((direction * (step - np.log(2.0)), direction * step))
            return float(np.exp(optimize.brentq(excess, low, high, xtol=1e-6)))
    return float(np.inf if stable else 0.0)


def phase_margin(loop: SampledLoop) -> tuple[float, float]:
    """(phase margin in degrees, crossover in Hz) from the characteristic loci of L.

    The eigenvalues of ``L(e^(jwT))`` (both motors broken at once) on a log grid up to
    Nyquist: where a locus crosses |lambda| = 1, the margin is ``180 + arg(lambda)``; the
    smallest (in absolute value) is returned, ``(inf, nan)`` without a crossing.
    """
    frequency = np.geomspace(MARGIN_GRID_LOW_HZ, 0.4999 / loop.period_s, MARGIN_GRID_POINTS)
    loci = np.linalg.eigvals(loop.loop_response(frequency))
    loci = np.take_along_axis(loci, np.argsort(np.abs(loci), axis=1), axis=1)
    best = (np.inf, np.nan)
    for branch in loci.T:
        level = np.log(np.abs(branch))
        for k in np.nonzero(np.sign(level[:-1]) != np.sign(level[1:]))[0]:
            fraction = level[k] / (level[k] - level[k + 1])
            angle = np.angle(branch[k]) + fraction * np.angle(branch[k + 1] / branch[k])
            margin = (np.degrees(angle) + 360.0) % 360.0 - 180.0
            if abs(margin) < abs(best[0]):
                crossover = frequency[k] * (frequency[k + 1] / frequency[k]) ** fraction
                best = (float(margin), float(crossover))
    return best


GAIN_SEARCH_OCTAVES = 12
MARGIN_GRID_LOW_HZ = 0.05
MARGIN_GRID_POINTS = 4000


@dataclass(frozen=True)
class LoopAssessment:
    """The sampled loop of one gain set on the realistic plant.

    ``factor``: the gains are the high gains divided by it. ``travel_damping``: the sampled
    loop's travel pair (``travel_damping``); ``rigid_damping``: the same gains on the rigid
    mass in continuous time (``rigid_damping``). ``weakest_damping`` is the smallest damping
    ratio of any closed-loop pole (negative: a growing mode), at ``weakest_frequency_hz``.
    """

    factor: float
    pk1v: float
    pk2v: float
    spectral_radius: float
    gain_margin: float
    phase_margin_deg: float
    crossover_hz: float
    travel_damping: float
    rigid_damping: float
    travel_poles: np.ndarray
    weakest_damping: float
    weakest_frequency_hz: float

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def growth(self) -> str:
        """What grows in an unstable loop, in a servo engineer's terms."""
        if self.weakest_damping < 0.0:
            return (f"a {self.weakest_frequency_hz:.0f} Hz mode grows (damping ratio"
                    f" {self.weakest_damping:+.4f})")
        return ("a real pole lies outside the unit circle (spectral radius"
                f" {self.spectral_radius:.5f})")

    def row(self) -> str:
        gm = 20.0 * np.log10(self.gain_margin) if 0.0 < self.gain_margin < np.inf else np.nan
        return (f"{self.factor:7.3f} {self.pk1v:9.1f} {self.pk2v:9.2f} {self.spectral_radius:8.5f}"
                f" {gm:+8.2f} {self.phase_margin_deg:8.1f} {self.crossover_hz:8.2f}"
                f" {self.travel_damping:7.3f} {self.rigid_damping:7.3f}"
                f" {self.weakest_damping:+8.4f}"
                f" {self.weakest_frequency_hz:8.1f}")


TABLE_HEADER = (" factor      PK1V      PK2V   radius  GM (dB)  PM (deg)  fc (Hz)"
                "  zeta_y  rigid  zeta_min  at (Hz)")


def scaled_gains(pdf: PdfParameters, factor: float) -> PdfParameters:
    """``pdf`` with PK1V and PK2V divided by ``factor`` (the paper's proportional reduction)."""
    return dataclasses.replace(pdf, pk1v=pdf.pk1v / factor, pk2v=pdf.pk2v / factor)


def assess(pdf: PdfParameters, plant: PlantConfig, factor: float = 1.0,
           delay_s: float | None = None) -> LoopAssessment:
    """Stability, margins and damping of ``pdf`` lowered by ``factor`` on ``plant``."""
    lowered = scaled_gains(pdf, factor)
    loop = sampled_loop(lowered, plant, delay_s=delay_s)
    poles = loop.poles_s
    zeta, pair = travel_damping(poles, lowered.position_gain_per_s > 0.0)
    oscillatory = poles[np.abs(poles.imag) > 1e-9]
    ratios = -oscillatory.real / np.abs(oscillatory)
    weakest = int(np.argmin(ratios)) if ratios.size else None
    pm, crossover = phase_margin(loop)
    return LoopAssessment(
        factor=factor, pk1v=lowered.pk1v, pk2v=lowered.pk2v,
        spectral_radius=loop.spectral_radius, gain_margin=gain_margin(lowered, plant, delay_s),
        phase_margin_deg=pm, crossover_hz=crossover, travel_damping=zeta,
        rigid_damping=rigid_damping(lowered, plant.platform), travel_poles=pair,
        weakest_damping=float(ratios[weakest]) if weakest is not None else np.nan,
        weakest_frequency_hz=(float(abs(oscillatory[weakest].imag) / (2.0 * np.pi))
                              if weakest is not None else np.nan))


def critical_damping_factor(pdf: PdfParameters, plant: PlantConfig,
                            delay_s: float | None = None) -> float:
    """The factor at which the lowered loop's travel pair is critically damped (zeta = 1).

    Both gains divided by f: on a rigid mass ``zeta = (b + 2|PK2V|) / (2 sqrt(2 PK1V m))``
    falls as ``1/sqrt(f)``, so f is about zeta(1)^2 (``rigid_critical_factor``); this is the
    sampled loop's own value: the first crossing of zeta = 1 on a log grid of factors from 1,
    then bisection. ValueError if zeta never crosses 1 there.
    """
    integral = pdf.position_gain_per_s > 0.0

    def excess(log_factor: float) -> float:
        loop = sampled_loop(scaled_gains(pdf, float(np.exp(log_factor))), plant, delay_s=delay_s)
        return travel_damping(loop.poles_s, integral)[0] - 1.0

    grid = np.log(np.geomspace(1.0, CRITICAL_SEARCH_MAX_FACTOR, CRITICAL_SEARCH_POINTS))
    values = [excess(x) for x in grid]
    for k in range(len(grid) - 1):
        if values[k] > 0.0 >= values[k + 1]:  # NaN compares False: no pair, no crossing
            return float(np.exp(optimize.brentq(excess, grid[k], grid[k + 1], xtol=1e-8)))
    raise ValueError("the travel pair's damping does not cross 1 for factors 1 to"
                     f" {CRITICAL_SEARCH_MAX_FACTOR:g}")


CRITICAL_SEARCH_MAX_FACTOR = 1000.0
CRITICAL_SEARCH_POINTS = 61


def first_stable_factor(pdf: PdfParameters, plant: PlantConfig, start: float,
                        delay_s: float | None = None) -> float | None:
    """The smallest factor from ``start`` up, on a log grid as fine as the critical search's,
    at which the lowered loop is stable; None if there is none up to
    CRITICAL_SEARCH_MAX_FACTOR (a mode that lower gains do not damp, e.g. an undamped one
    that the loop's delay turns unstable at any gain)."""
    if start >= CRITICAL_SEARCH_MAX_FACTOR:
        return None
    points = max(2, int(np.ceil((CRITICAL_SEARCH_POINTS - 1)
                                * np.log(CRITICAL_SEARCH_MAX_FACTOR / start)
                                / np.log(CRITICAL_SEARCH_MAX_FACTOR))) + 1)
    for f in np.geomspace(start, CRITICAL_SEARCH_MAX_FACTOR, points):
        if sampled_loop(scaled_gains(pdf, float(f)), plant, delay_s=delay_s).spectral_radius < 1.0:
            return float(f)
    return None


def rigid_damping(pdf: PdfParameters, platform: PlatformParameters) -> float:
    """zeta of the two PDF loops on the rigid mass, continuous time (no sampling, no modes).

    ``m s^2 + (b - 2 g PK2V) s + 2 g PK1V``: ``zeta = (b - 2 g PK2V) / (2 sqrt(2 g PK1V m))``.
    """
    g = pdf.velocity_gain_scale
    return float((platform.air_damping_n_s_m - 2.0 * g * pdf.pk2v)
                 / (2.0 * np.sqrt(2.0 * g * pdf.pk1v * platform.mass_kg)))


def rigid_critical_factor(pdf: PdfParameters, platform: PlatformParameters) -> float:
    """The factor f at which ``rigid_damping`` of the gains divided by f is 1.

    Without air damping ``zeta(f) = zeta(1) / sqrt(f)``, so ``f = zeta(1)^2``; with it,
    ``(b + D/f)^2 = 4 m K / f`` (D = -2 g PK2V, K = 2 g PK1V), a quadratic in 1/f.
    """
    g = pdf.velocity_gain_scale
    m, b = platform.mass_kg, platform.air_damping_n_s_m
    damping, stiffness = -2.0 * g * pdf.pk2v, 2.0 * g * pdf.pk1v
    # (b + D/f)^2 = 4 m K / f, a quadratic in x = 1/f: D^2 x^2 + (2 b D - 4 m K) x + b^2 = 0
    roots = np.roots([damping ** 2, 2.0 * b * damping - 4.0 * m * stiffness, b ** 2])
    x = roots[np.isreal(roots)].real
    return float(1.0 / np.max(x))


def lowering_table(pdf: PdfParameters, plant: PlantConfig, factors,
                   delay_s: float | None = None) -> list[LoopAssessment]:
    """``assess`` for each factor (the gain-lowering study)."""
    return [assess(pdf, plant, float(f), delay_s) for f in factors]


def closed_form_gains(smc_params: SmcParameters) -> tuple[np.ndarray, np.ndarray]:
    """PK1V_i, PK2V_i from the module docstring's formulas (m, b, d1, d2, lambda1, K1, phi1).

    Independent of ``reduce_smc_to_pdf``'s matrix algebra: the check of the reduction.
    """
    model = smc_params.design_model
    m, b = model.mass_kg, model.air_damping_n_s_m
    lam, k1, phi1 = -smc_params.sliding_pole_travel, smc_params.k1, smc_params.phi1
    share = np.array([model.d2_m, model.d1_m]) / (model.d1_m + model.d2_m)
    return m * k1 * lam / phi1 * share, -(m * lam - b + m * k1 / phi1) * share
