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

import numpy as np
from scipy import signal

from platform_sim._kernels import PDF_CONSTANTS, PDF_STATE, STATUS, pdf_step
from platform_sim.model.analytical import AnalyticalPlatform
from platform_sim.model.parameters import PlatformParameters
from platform_sim.parameter_spec import spec, validate_fields
from servo_controller.feedback import FEEDBACK_SOURCES, FeedbackEstimator
from servo_controller.laws.common import (
    design_warning,
    kernel_forces,
    kernel_inputs,
    layout_vector,
)
from servo_controller.laws.excitation import INJECTION_POINTS, Excitation, ExcitationSignal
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


# The servo's per-period state (``PdfServo.state``; its layout is the kernel's): velocity-loop
# integrators z_i, held velocity commands Vcmd_i, move-command velocities dr_i / T_p, the last
# position-loop reference r_i (valid once HAS_PREVIOUS is 1), the velocity-loop tick, the sync
# error and its alarm (1), and the feedback estimator's memory (three values).
Z, VELOCITY_COMMAND, SYNC_ERROR, SYNC_ALARM, FEEDBACK_MEMORY, STATE_SIZE = (
    PDF_STATE[name] for name in ("integrator", "velocity_command", "sync_error", "sync_alarm",
                                 "feedback", "size"))
NO_INJECTION = -1.0
INJECTION_CODES = {point: STATUS[f"{point.removesuffix('_command')}_injection"]
                   for point in INJECTION_POINTS}
"""The kernel's code of each injection point of an excitation (NO_INJECTION: none)."""


def pdf_constants(params: PdfParameters, period_s: float) -> np.ndarray:
    """What ``pdf_step`` needs per period, evaluated once (``PDF_CONSTANTS``' layout)."""
    g, model = params.velocity_gain_scale, params.design_model
    return layout_vector(PDF_CONSTANTS, {
        "ratio": params.position_loop_ratio, "gain_scale": g, "pk1v": params.pk1v,
        "pk2v": params.pk2v,
        "bound": params.integrator_limit_n / (g * params.pk1v) if params.pk1v > 0.0 else 0.0,
        "acceleration_gain": params.acceleration_feedforward * motor_masses_kg(params),
        "velocity_share": params.velocity_loop_feedforward, "limit": params.force_limit_n,
        "injection": (INJECTION_CODES[params.excitation.injection]
                      if params.excitation.is_active else NO_INJECTION),
        "period": period_s, "kpos": params.position_gain_per_s,
        "kvff": params.velocity_feedforward, "position_period": params.position_loop_period_s,
        "sync_gain": params.tandem_sync_gain, "sync_limit": params.sync_error_limit_m,
        "geometry": _motor_geometry(model), "from_scales": params.feedback_source == "scales",
        "d1": model.d1_m, "d2": model.d2_m})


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
    state, constants : np.ndarray
        What ``pdf_step`` reads and updates every period (``PDF_STATE``, ``PDF_CONSTANTS``).
    sync_error_m : float
        The last synchronisation error ``(y1 - y2) - (r1 - r2)`` (m), read from ``state``.
    alarms : set of str
        Active alarms (``"sync_error"``), read from ``state``: a new set at each reading.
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
        self.warnings: list[str] = []
        self.set_parameters(params)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators, filters and position-loop phase; forget the last sample."""
        self.state = np.zeros(STATE_SIZE)
        self._feedback.previous = self.state[FEEDBACK_MEMORY:FEEDBACK_MEMORY + 3]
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
        self.constants = pdf_constants(params, self.period_s)
        self.parameters = params

    @property
    def integrator_m(self) -> np.ndarray:
        """The velocity-loop integrators z_1, z_2 (m of integrated velocity error)."""
        return self.state[Z:Z + 2].copy()

    @property
    def integrator_force_n(self) -> np.ndarray:
        """The integral terms g PK1V z_i (N)."""
        p = self.parameters
        return p.velocity_gain_scale * p.pk1v * self.integrator_m

    @property
    def velocity_command(self) -> np.ndarray:
        """The held velocity commands Vcmd_1, Vcmd_2 (m/s)."""
        return self.state[VELOCITY_COMMAND:VELOCITY_COMMAND + 2].copy()

    @property
    def sync_error_m(self) -> float:
        """The last synchronisation error ``(y1 - y2) - (r1 - r2)`` (m)."""
        return float(self.state[SYNC_ERROR])

    @property
    def alarms(self) -> set[str]:
        """Active alarms."""
        return {SYNC_ERROR_ALARM} if self.state[SYNC_ALARM] else set()

    @property
    def kernel_arguments(self) -> tuple[np.ndarray, ...] | None:
        """``pdf_step``'s arguments before the measurement (None with an excitation, which
        is computed per period outside the kernels)."""
        return None if self.parameters.excitation.is_active else self._step_arguments

    @property
    def _step_arguments(self) -> tuple[np.ndarray, ...]:
        """``pdf_step``'s arguments before the measurement: state, constants, both filters."""
        return (self.state, self.constants, *self._torque_filter.kernel_arguments,
                *self._notch.kernel_arguments)

    def compute(self, measurement, reference: ReferenceSample) -> np.ndarray:
        """Motor forces F_1, F_2 (N) for this velocity-loop period; ValueError if not finite.

        By the kernel ``pdf_step`` (platform_sim/kernels.c), which the in-process loop calls
        too.
        """
        inputs = kernel_inputs(measurement, reference, self._excitation
                               if self.parameters.excitation.is_active else None)
        out = np.empty(2)
        return kernel_forces(pdf_step(*self._step_arguments, *inputs, out), out)
