"""FANUC-style I-P (pseudo-derivative feedback, PDF) servo: one loop per motor, on its own scale.

Per motor i, with y_i, v_i its travel and velocity (``y1 = y - d1 xi``, ``y2 = y + d2 xi``) and
r_i its reference (``r1 = r_y - d1 r_xi``, ``r2 = r_y + d2 r_xi``)::

    position loop, every position-loop period T_p:
        Vcmd_i = Kpos (r_i - y_i) + kvff dr_i / T_p  -+ k_s sigma / 2       (held over T_p)
    velocity loop, every velocity-loop period T_v (the period compute() is called at):
        z_i   += T_v (Vcmd_i - v_i)                        (clamped: |g PK1V z_i| <= limit)
        F_i    = g (PK1V z_i + PK2V (v_i - kvlff dr_i / T_p)) + kaff m_i r_i''
                                                           -> torque filter -> notch -> clip

``dr_i`` is the reference's increment over the position period (the move command an
interpolator hands a FANUC position loop), ``g = 1 + load_inertia_ratio``, ``sigma`` the
synchronisation error ``(y1 - y2) - (r1 - r2)`` (minus for motor 1, plus for motor 2) and
``m_i`` the mass share of motor i. With Kpos = 0 the law is the paper's
``C(s) = g (PK2V s - PK1V)/s`` on the measured velocity plus ``g PK1V kvff (r_i - y_i(0))``:
with kvff = 1 (the default) a position PD with P = PK1V, D = -PK2V, no closed-loop zero.
Since ``integral(Vcmd - v) = kvff (r - y) + Kpos integral(r - y)`` (kvff = 1), Kpos adds the
integral action that removes the Coulomb-friction offset (notes 3(a)). With kvlff = 0 (the
paper's law) the P term acts on the measured velocity alone, so a ramp at speed v lags by
|PK2V| v / PK1V (11 mm at the 30 mm, 1 s cycloid's peak speed with either gain set); kaff
does not remove that lag. The velocity-loop feed-forward kvlff feeds the move command's
velocity dr_i / T_p into the P term: in a steady ramp (F = 0, v_i = dr_i / T_p = v) the
integral term holds g PK1V z_i = -g PK2V (1 - kvlff) v, so the lag is
(1 - kvlff) |PK2V| v / PK1V and vanishes with kvlff = 1 (the P term then acts on the velocity
error, a PI velocity loop). The move command, not the reference's r_i', because it is the
reference velocity as the scales' differenced velocity sees it, half a position period old:
with r_i' the loop would drive v(t - T/2) onto r'(t) and lead by T v / 2 on a curved move.

An injected test signal e_i (``excitation``, see ``laws/excitation.py``) is added to r_i
(``position_command``), to Vcmd_i at every velocity-loop period (``velocity_command``, FANUC's
velocity-loop frequency response) or to F_i before the filters (``force``, the torque-command
injection of an identification).

At the first period after ``reset`` the platform's own position is taken as the previous
move command, so a reference that starts away from the platform is a step at t = 0.
"""
from dataclasses import dataclass, field

import cython
import numpy as np
from cython.cimports.libc.math import fabs, fmod

from platform_sim.model.analytical import AnalyticalPlatform
from platform_sim.model.parameters import PlatformParameters
from platform_sim.parameter_spec import spec, validate_fields
from servo_controller.feedback import FEEDBACK_SOURCES, FeedbackEstimator
from servo_controller.laws.common import (
    FORCES,
    NON_FINITE_FORCE,
    design_warning,
    kernel_forces,
    kernel_inputs,
)

if cython.compiled:  # the per-period functions at C level (the .pxd files' declarations)
    from cython.cimports.servo_controller.feedback import feedback_values
    from cython.cimports.servo_controller.laws.common import LawPeriod, clip, finite_pair
else:
    from servo_controller.feedback import feedback_values
    from servo_controller.laws.common import LawPeriod, clip, finite_pair
from servo_controller.laws.excitation import Excitation, ExcitationSignal
from servo_controller.laws.filters import (
    IDENTITY,
    DiscreteFilter,
    discrete_low_pass,
    discrete_notch,
    low_pass_prototype,
    notch_prototype,
)
from servo_controller.reference import ReferenceSample

SYNC_ERROR_ALARM = "sync_error"
MASS_SPLITS = ("lever", "equal")


@dataclass(frozen=True)
class PdfParameters:
    """Gains and options of the per-motor I-P servo (SI units; FANUC names in the descriptions).

    The defaults are the paper's reduced gains (PK1V = 1600, PK2V = -149.56, a critically
    damped double pole near -21 rad/s on 7 kg) in the paper-literal form: no position loop
    (Kpos = 0), the reference as the move command (kvff = 1), 1 ms loops.
    """

    pk1v: float = field(default=1600.0, metadata=spec(
        "PK1V, velocity-loop integral gain: N per metre of integrated velocity error",
        unit="N/m", low=0.0, high=1e9))
    pk2v: float = field(default=-149.56, metadata=spec(
        "PK2V, velocity-loop proportional gain on the measured velocity (negative by FANUC"
        " convention: a damping)", unit="N s/m", low=-1e8, high=1e8))
    position_gain_per_s: float = field(default=0.0, metadata=spec(
        "position gain Kpos (FANUC servo loop gain); 0 = the paper-literal C(s)", unit="1/s",
        low=0.0, high=1e4))
    load_inertia_ratio: float = field(default=0.0, metadata=spec(
        "load inertia ratio (FANUC LDINT / 256): both velocity gains are scaled by 1 + ratio",
        low=0.0, high=1000.0))
    velocity_feedforward: float = field(default=1.0, metadata=spec(
        "kvff, FANUC position feed-forward coefficient: fraction of the move command fed into"
        " the velocity command (1 with Kpos = 0 to track at all)", low=0.0, high=1.0))
    velocity_loop_feedforward: float = field(default=0.0, metadata=spec(
        "kvlff, velocity-loop feed-forward: fraction of the move command's velocity dr_i / T_p"
        " the PK2V term acts on besides the measured one, PK2V (v_i - kvlff dr_i / T_p); 0 = the"
        " paper's"
        " I-P (a ramp lags |PK2V| v / PK1V), 1 = no steady lag", low=0.0, high=1.0))
    acceleration_feedforward: float = field(default=0.0, metadata=spec(
        "kaff, FANUC velocity feed-forward coefficient: kaff m_i r_i'' added to the force"
        " command", low=0.0, high=1.0))
    integrator_limit_n: float = field(default=300.0, metadata=spec(
        "anti-windup: largest force the integral term g PK1V z may command (it also caps the"
        " speed the I-P loop can reach at about this / |g PK2V|)", unit="N", low=0.0, high=1e7))
    torque_filter_hz: float = field(default=0.0, metadata=spec(
        "torque command filter (first-order low-pass) cutoff; 0 = off", unit="Hz", low=0.0,
        high=1e6))
    notch_frequency_hz: float = field(default=0.0, metadata=spec(
        "resonance elimination (notch) filter centre; 0 = off", unit="Hz", low=0.0, high=1e6))
    notch_q: float = field(default=2.0, metadata=spec(
        "notch quality factor: centre over the -3 dB bandwidth", low=0.05, high=1000.0))
    notch_depth_db: float = field(default=20.0, metadata=spec(
        "notch attenuation at its centre", unit="dB", low=0.0, high=200.0))
    force_limit_n: float = field(default=300.0, metadata=spec(
        "the force command of each motor is clipped to +- this", unit="N", low=0.0, high=1e7))
    velocity_loop_period_s: float = field(default=1e-3, metadata=spec(
        "velocity-loop period: the period compute() is called at", unit="s", low=1e-6,
        high=0.1, read_only=True))
    position_loop_period_s: float = field(default=1e-3, metadata=spec(
        "position-loop period, an integer multiple of the velocity-loop period", unit="s",
        low=1e-6, high=1.0))
    feedback_source: str = field(default="true_state", metadata=spec(
        "what the loops measure: the true state or the two emulated scales",
        choices=FEEDBACK_SOURCES))
    tandem_sync_gain: float = field(default=0.0, metadata=spec(
        "synchronous control: velocity command per metre of sync error (y1-y2)-(r1-r2), half"
        " to each motor with opposite signs; 0 = off", unit="1/s", low=0.0, high=1e5))
    sync_error_limit_m: float = field(default=0.0, metadata=spec(
        "the 'sync_error' alarm is active while |sync error| exceeds this; 0 = no alarm",
        unit="m", low=0.0, high=1.0))
    motor_mass_split: str = field(default="lever", metadata=spec(
        "mass m_i each motor's acceleration feed-forward moves: 'lever' m d_other/(d1+d2)"
        " (no yaw torque for a pure travel), 'equal' m/2", choices=MASS_SPLITS))
    allow_unstable_design: bool = field(default=False, metadata=spec(
        "run a design whose linear closed loop is unstable (recorded as a warning)"))
    design_model: PlatformParameters = field(default_factory=PlatformParameters, metadata=spec(
        "the servo's own copy of the plant parameters: motor geometry d1, d2 (per-motor"
        " references, scale feedback) and mass m (acceleration feed-forward)"))
    excitation: Excitation = field(default_factory=Excitation, metadata=spec(
        "injected test signal (identification, frequency responses): added to the force"
        " command before the filters, to the velocity command or to the position command"))

    def __post_init__(self) -> None:
        validate_fields(self)
        ratio = self.position_loop_period_s / self.velocity_loop_period_s
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(f"position_loop_period_s: {self.position_loop_period_s} s is not an"
                             f" integer multiple of velocity_loop_period_s"
                             f" {self.velocity_loop_period_s} s")
        nyquist_hz = 0.5 / self.velocity_loop_period_s
        for name in ("torque_filter_hz", "notch_frequency_hz"):
            if getattr(self, name) >= nyquist_hz:
                raise ValueError(f"{name}: {getattr(self, name)} Hz must be below the velocity"
                                 f" loop's Nyquist frequency {nyquist_hz:g} Hz")

    @property
    def position_loop_ratio(self) -> int:
        """Velocity-loop periods per position-loop period."""
        return round(self.position_loop_period_s / self.velocity_loop_period_s)

    @property
    def velocity_gain_scale(self) -> float:
        """g = 1 + load_inertia_ratio, the factor on PK1V and PK2V."""
        return 1.0 + self.load_inertia_ratio


def motor_masses_kg(params: PdfParameters) -> np.ndarray:
    """m_1, m_2 (kg) for the acceleration feed-forward (see ``motor_mass_split``)."""
    platform = params.design_model
    if params.motor_mass_split == "equal":
        return np.full(2, platform.mass_kg / 2.0)
    span = platform.d1_m + platform.d2_m
    return platform.mass_kg * np.array([platform.d2_m, platform.d1_m]) / span


def _motor_geometry(platform: PlatformParameters) -> np.ndarray:
    """(2, 2) R with ``[y1, y2] = R [y, xi]`` (and likewise for the reference)."""
    return np.array([[1.0, -platform.d1_m], [1.0, platform.d2_m]])


def force_filter_prototype(params: PdfParameters) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (b, a) of torque filter and notch in series (1/1 when both are off)."""
    b, a = IDENTITY
    if params.torque_filter_hz > 0.0:
        lb, la = low_pass_prototype(params.torque_filter_hz)
        b, a = np.polymul(b, lb), np.polymul(a, la)
    if params.notch_frequency_hz > 0.0:
        nb, na = notch_prototype(params.notch_frequency_hz, params.notch_q, params.notch_depth_db)
        b, a = np.polymul(b, nb), np.polymul(a, na)
    return b, a


@dataclass(frozen=True)
class LinearClosedLoop:
    """The continuous-time linear closed loop ``s' = a s + b rho`` of the PDF servo on the plant.

    The first four states are the platform's ``[y, v, xi, w]``; then the position-error
    integrators that inputs can reach, then the force filters' states. ``rho`` is a constant
    reference ``[r_y, r_xi]`` (m, rad) switched on at t = 0 with the loop at rest at zero, which
    is how ``PdfServo`` sees a reference step.
    """

    a: np.ndarray
    b: np.ndarray

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a)

    @property
    def is_stable(self) -> bool:
        return bool(np.all(self.poles.real < 0.0))


def linear_closed_loop(params: PdfParameters, platform: PlatformParameters) -> LinearClosedLoop:
    """The PDF servo's linear closed loop on the analytical platform, in continuous time.

    Notes
    -----
    Plant: ``x' = A x + B F`` (paper eq. 10 without friction); the controller's geometry is
    taken to be the plant's. Controller, per motor, with the
    integrator written as ``c_i = z_i + y_i - kvff r_i``::

        c_i'   = Kpos (r_i - y_i) -+ k_s sigma / 2
        F_cmd  = g PK1V (c_i - y_i + kvff r_i) + g PK2V v_i,   F = filters(F_cmd)

    In the basis ``c_sum = (c1 + c2)/2``, ``c_diff = (c1 - c2)/2``:
    ``c_sum' = Kpos (mean r_i - mean y_i)`` and ``c_diff' = -(Kpos + k_s) sigma / 2``. An
    integrator whose gain is zero is a constant of integration no input reaches (a pole at 0
    that is not a pole of any transfer function) and is left out. Ignored: friction, the
    position loop's sampling, the force clip and the acceleration and velocity-loop
    feed-forwards (a constant reference has neither r' nor r'').
    """
    plant = AnalyticalPlatform(platform)
    a_plant, b_plant = plant.state_matrices(0.0)
    r_geometry = _motor_geometry(platform)
    c_pos = np.hstack([r_geometry[:, :1], np.zeros((2, 1)), r_geometry[:, 1:], np.zeros((2, 1))])
    c_vel = np.roll(c_pos, 1, axis=1)
    g, kpos, ks = params.velocity_gain_scale, params.position_gain_per_s, params.tandem_sync_gain
    sigma_row = np.array([[1.0, -1.0]])
    mean_row = np.array([[0.5, 0.5]])
    integrators = []  # (column of E mapping the state to (c1, c2), d/dt row on x, row on rho)
    if kpos > 0.0:
        integrators.append((np.array([1.0, 1.0]), -kpos * mean_row @ c_pos,
                            kpos * mean_row @ r_geometry))
    if kpos + ks > 0.0:
        gain = -(kpos + ks) / 2.0
        integrators.append((np.array([1.0, -1.0]), gain * sigma_row @ c_pos,
                            -gain * sigma_row @ r_geometry))
    n_int = len(integrators)
    e = np.array([col for col, _, _ in integrators]).reshape(n_int, 2).T
    int_x = np.array([row[0] for _, row, _ in integrators]).reshape(n_int, 4)
    int_rho = np.array([row[0] for _, _, row in integrators]).reshape(n_int, 2)

    k_x = g * (-params.pk1v * c_pos + params.pk2v * c_vel)
    k_c = g * params.pk1v * e
    k_rho = g * params.pk1v * params.velocity_feedforward * r_geometry
    filter_b, filter_a = force_filter_prototype(params)
    if filter_a.size > 1:
        from scipy import signal  # only with a filter: scipy.signal takes a second to import
    af, bf, cf, df = (signal.tf2ss(filter_b, filter_a) if filter_a.size > 1
                      else (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                            filter_b[:1, None] / filter_a[0]))
    identity = np.eye(2)
    af2, bf2, cf2, df2 = (np.kron(identity, af), np.kron(identity, bf), np.kron(identity, cf),
                          float(df[0, 0]) * identity)
    n_f = af2.shape[0]
    # F = cf2 eta + df2 (k_x x + k_c c + k_rho rho)
    a_cl = np.block([
        [a_plant + b_plant @ df2 @ k_x, b_plant @ df2 @ k_c, b_plant @ cf2],
        [int_x, np.zeros((n_int, n_int)), np.zeros((n_int, n_f))],
        [bf2 @ k_x, bf2 @ k_c, af2],
    ])
    b_cl = np.vstack([b_plant @ df2 @ k_rho, int_rho, bf2 @ k_rho])
    return LinearClosedLoop(a_cl, b_cl)


def linear_closed_loop_poles(params: PdfParameters, platform: PlatformParameters) -> np.ndarray:
    """Poles (rad/s) of ``linear_closed_loop(params, platform)``: travel, yaw, filter modes."""
    return linear_closed_loop(params, platform).poles


class PdfLaw(LawPeriod):
    """The I-P law of the module docstring, one period at a time: its state between periods,
    its constants (``configure``) and its period (``step``); typed by ``pdf.pxd``."""

    def __init__(self, torque, notch, previous):
        self.torque, self.notch, self.previous = torque, notch, previous  # filters, feedback's
        self.feedback, self.filtered = np.zeros(8), np.zeros(2)
        self.reset()

    def reset(self):
        """Zero the integrators, held commands and position-loop phase (not the filters)."""
        self.z_1 = self.z_2 = self.velocity_command_1 = self.velocity_command_2 = 0.0
        self.move_1 = self.move_2 = self.previous_1 = self.previous_2 = 0.0
        self.has_previous, self.ticks = False, 0.0
        self.sync_error, self.sync_alarm = 0.0, False

    def configure(self, params, period_s):
        """The constants of ``params`` at the period ``period_s``, from the next period on."""
        g, model = params.velocity_gain_scale, params.design_model
        self.ratio, self.gain_scale = float(params.position_loop_ratio), g
        self.pk1v, self.pk2v = params.pk1v, params.pk2v
        self.bound = params.integrator_limit_n / (g * params.pk1v) if params.pk1v > 0.0 else 0.0
        self.acceleration_gain_1, self.acceleration_gain_2 = (
            params.acceleration_feedforward * motor_masses_kg(params)).tolist()
        self.velocity_share, self.limit = params.velocity_loop_feedforward, params.force_limit_n
        injection = params.excitation.injection if params.excitation.is_active else ""
        self.inject_force = injection == "force"
        self.inject_velocity = injection == "velocity_command"
        self.inject_position = injection == "position_command"
        self.period, self.kpos = period_s, params.position_gain_per_s
        self.kvff = params.velocity_feedforward
        self.position_period = params.position_loop_period_s
        self.sync_gain, self.sync_limit = params.tandem_sync_gain, params.sync_error_limit_m
        (self.r_11, self.r_12), (self.r_21, self.r_22) = _motor_geometry(model).tolist()
        self.from_scales = params.feedback_source == "scales"
        self.d1, self.d2 = model.d1_m, model.d2_m

    @cython.locals(y1=cython.double, v1=cython.double, y2=cython.double, v2=cython.double,
                   r1=cython.double, r2=cython.double, previous_1=cython.double,
                   previous_2=cython.double, sync_error=cython.double, sync=cython.double,
                   move1=cython.double, move2=cython.double, added1=cython.double,
                   added2=cython.double, z1=cython.double, z2=cython.double,
                   a1=cython.double, a2=cython.double, p1=cython.double, p2=cython.double)
    def step(self, position, velocity, reference, injected, out):
        """One velocity-loop period (``LawPeriod.step``); the position loop every
        ``ratio``-th."""
        feedback = self.feedback
        feedback_values(self.from_scales, self.d1, self.d2, self.period, position, velocity,
                        self.previous, feedback)
        y1, v1, y2, v2 = feedback[4], feedback[5], feedback[6], feedback[7]
        if fmod(self.ticks, self.ratio) == 0.0:  # the position loop
            r1 = self.r_11 * reference[0] + self.r_12 * reference[1]
            r2 = self.r_21 * reference[0] + self.r_22 * reference[1]
            if self.inject_position:
                r1 = r1 + injected[0]
                r2 = r2 + injected[1]
            previous_1 = self.previous_1 if self.has_previous else y1
            previous_2 = self.previous_2 if self.has_previous else y2
            self.previous_1, self.previous_2, self.has_previous = r1, r2, True
            sync_error = (y1 - y2) - (r1 - r2)
            sync = self.sync_gain * sync_error / 2.0
            move1 = (r1 - previous_1) / self.position_period
            move2 = (r2 - previous_2) / self.position_period
            self.move_1, self.move_2 = move1, move2
            self.velocity_command_1 = self.kpos * (r1 - y1) + self.kvff * move1 + sync * -1.0
            self.velocity_command_2 = self.kpos * (r2 - y2) + self.kvff * move2 + sync * 1.0
            self.sync_error = sync_error
            self.sync_alarm = 0.0 < self.sync_limit and self.sync_limit < fabs(sync_error)
        self.ticks += 1.0
        added1 = injected[0] if self.inject_velocity else 0.0
        added2 = injected[1] if self.inject_velocity else 0.0
        z1 = clip(self.z_1 + self.period * ((self.velocity_command_1 + added1) - v1),
                  -self.bound, self.bound)
        z2 = clip(self.z_2 + self.period * ((self.velocity_command_2 + added2) - v2),
                  -self.bound, self.bound)
        a1 = self.r_11 * reference[4] + self.r_12 * reference[5]
        a2 = self.r_21 * reference[4] + self.r_22 * reference[5]
        p1 = v1 - self.velocity_share * self.move_1  # less the fed-forward share
        p2 = v2 - self.velocity_share * self.move_2
        added1 = injected[0] if self.inject_force else 0.0
        added2 = injected[1] if self.inject_force else 0.0
        out[0] = (self.gain_scale * (self.pk1v * z1 + self.pk2v * p1)
                  + self.acceleration_gain_1 * a1 + added1)
        out[1] = (self.gain_scale * (self.pk1v * z2 + self.pk2v * p2)
                  + self.acceleration_gain_2 * a2 + added2)
        if not finite_pair(out):
            return NON_FINITE_FORCE
        self.z_1, self.z_2 = z1, z2
        self.torque.step_into(out, self.filtered)
        self.notch.step_into(self.filtered, out)
        out[0] = clip(out[0], -self.limit, self.limit)
        out[1] = clip(out[1], -self.limit, self.limit)
        return FORCES if finite_pair(out) else NON_FINITE_FORCE


class PdfServo:
    """The I-P servo of the module docstring, one loop per motor.

    Parameters
    ----------
    params : PdfParameters
    platform : PlatformParameters
        The plant the design check evaluates the linear closed loop on (pass
        ``params.design_model`` for the nominal check). The law itself uses only
        ``params.design_model``.
    period_s : float
        The period compute() is called at; must equal ``params.velocity_loop_period_s``.

    Attributes
    ----------
    law : PdfLaw
        The law's per-period state and constants, which ``compute`` steps.
    sync_error_m : float
        The last synchronisation error ``(y1 - y2) - (r1 - r2)`` (m), read from ``law``.
    alarms : set of str
        Active alarms (``"sync_error"``), read from ``law``: a new set at each reading.
    warnings : list of str
        Design warnings (an unstable design allowed by ``allow_unstable_design``).
    """

    def __init__(self, params: PdfParameters, platform: PlatformParameters, period_s: float):
        self.platform = platform
        self._nominal_check = platform is params.design_model  # then a new model moves it
        self.period_s = float(period_s)
        model = params.design_model
        self._feedback = FeedbackEstimator(params.feedback_source, model.d1_m, model.d2_m,
                                           period_s)
        self._torque_filter = DiscreteFilter(*IDENTITY)
        self._notch = DiscreteFilter(*IDENTITY)
        self.law = PdfLaw(self._torque_filter, self._notch, self._feedback.previous)
        self.warnings: list[str] = []
        self.set_parameters(params)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators, filters and position-loop phase; forget the last sample."""
        self.law.reset()
        self._feedback.reset()
        self._torque_filter.reset()
        self._notch.reset()

    def set_parameters(self, params: PdfParameters) -> None:
        """New gains from the next period on, keeping integrators, filters and loop phase.

        ValueError (and the old parameters kept) if the velocity-loop period differs from
        ``period_s`` or the design is unstable and not allowed.
        """
        if not isinstance(params, PdfParameters):
            raise ValueError(f"parameters: need PdfParameters, got {type(params).__name__}")
        if abs(params.velocity_loop_period_s - self.period_s) > 1e-9 * self.period_s:
            raise ValueError(f"velocity_loop_period_s: {params.velocity_loop_period_s} s, but the"
                             f" servo runs at {self.period_s} s")
        platform = params.design_model if self._nominal_check else self.platform
        loop = linear_closed_loop(params, platform)
        warning = design_warning(
            loop.is_stable, params.allow_unstable_design,
            "PDF linear closed loop is unstable: poles with Re >= 0: "
            + ", ".join(f"{p:.4g}" for p in loop.poles if p.real >= 0.0))
        torque = (discrete_low_pass(params.torque_filter_hz, self.period_s)
                  if params.torque_filter_hz > 0.0 else IDENTITY)
        notch = (discrete_notch(params.notch_frequency_hz, params.notch_q, params.notch_depth_db,
                                self.period_s) if params.notch_frequency_hz > 0.0 else IDENTITY)
        if warning:
            self.warnings.append(warning)
        self.platform = platform
        model = params.design_model
        self._feedback.configure(params.feedback_source, model.d1_m, model.d2_m)
        self._torque_filter.set_coefficients(*torque)
        self._notch.set_coefficients(*notch)
        self._excitation = ExcitationSignal(params.excitation)
        self.law.configure(params, self.period_s)
        self.parameters = params

    @property
    def integrator_m(self) -> np.ndarray:
        """The velocity-loop integrators z_1, z_2 (m of integrated velocity error)."""
        return np.array([self.law.z_1, self.law.z_2])

    @property
    def integrator_force_n(self) -> np.ndarray:
        """The integral terms g PK1V z_i (N)."""
        p = self.parameters
        return p.velocity_gain_scale * p.pk1v * self.integrator_m

    @property
    def velocity_command(self) -> np.ndarray:
        """The held velocity commands Vcmd_1, Vcmd_2 (m/s)."""
        return np.array([self.law.velocity_command_1, self.law.velocity_command_2])

    @property
    def sync_error_m(self) -> float:
        """The last synchronisation error ``(y1 - y2) - (r1 - r2)`` (m)."""
        return self.law.sync_error

    @property
    def alarms(self) -> set[str]:
        """Active alarms."""
        return {SYNC_ERROR_ALARM} if self.law.sync_alarm else set()

    @property
    def excitation(self) -> ExcitationSignal | None:
        """The injected test signal, None if there is none."""
        return self._excitation if self.parameters.excitation.is_active else None

    def compute(self, measurement, reference: ReferenceSample) -> np.ndarray:
        """Motor forces F_1, F_2 (N) for this velocity-loop period; ValueError if not finite.

        By ``PdfLaw.step``, which the in-process loop steps too.
        """
        out = np.empty(2)
        return kernel_forces(self.law.step(*kernel_inputs(measurement, reference,
                                                          self.excitation), out), out)
