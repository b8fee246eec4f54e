"""The paper's sliding-mode controller (section 4), in tracking form, with its design checks.

State ``x = [y, v, xi, w]``, model ``x' = A(sgn(v xi)) x + B (u - d)`` (paper eq. 10, typos
fixed as in ``platform_sim.model.analytical``). The law (notes 3(d), paper eq. 11 plus the
reference, which eq. 11 lacks and without which the law cannot track a move)::

    S = H (x - x_ref),   u = (HB)^-1 (H x_ref' - H A x - K sat(S / phi))

with ``H = [[-p1, 1, 0, 0], [0, 0, -p2, 1]]`` (sliding poles p1, p2 < 0), ``K = diag(k1, k2)``
(paper: ``K = [K1 K2]``, notes typo 6) and ``sat`` the boundary layer (or ``sgn``). Outside the
layer ``S_i' = -K_i sgn(S_i) - (H B d)_i``, so V = S^T S falls and each |S_i| reaches phi_i within
``(|S_i(0)| - phi_i) / (K_i - |(H B d)_i|)`` (notes typo 8: eq. 12 ignores d). On S = 0 the error
decays as ``e_y' = p1 e_y`` and ``e_xi' = p2 e_xi``; inside the layer ``S' = -K phi^-1 S``.

Friction in A: the law evaluates ``A(sgn(v xi))`` with the measured v and xi, so the model's
yaw-induced friction terms k_r, k_m (paper eq. 5, 6) are cancelled with the rest of ``H A x``;
the Coulomb term ``W mu_s sgn(v)`` is the matched disturbance d that K must dominate.

An injected test signal (``excitation``, ``laws/excitation.py``) is added to u before the clip.
"""
from dataclasses import dataclass, field

import cython
import numpy as np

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
from servo_controller.reference import ReferenceSample

SWITCHING_LAWS = ("saturation", "sign")
_YAW_ROW, _YAW_COLUMN = 3, 2  # A[3, 2]: the yaw stiffness entry (k_e + k_m sgn(v xi)) / Iz


@dataclass(frozen=True)
class SmcParameters:
    """Design parameters of the SMC (defaults: notes section 3, H = [[11,1,0,0],[0,0,100,1]])."""

    sliding_pole_travel: float = field(default=-11.0, metadata=spec(
        "pole p1 of the travel error on the sliding surface, S1 = e_v - p1 e_y (stable if < 0)",
        unit="rad/s", low=-1e6, high=1e6))
    sliding_pole_yaw: float = field(default=-100.0, metadata=spec(
        "pole p2 of the yaw error on the sliding surface, S2 = e_w - p2 e_xi (stable if < 0)",
        unit="rad/s", low=-1e6, high=1e6))
    k1: float = field(default=40.0, metadata=spec(
        "reaching gain K1 of S1 (the rate at which |S1| falls outside the layer)",
        unit="m/s^2", low=0.0, high=1e8))
    k2: float = field(default=40.0, metadata=spec(
        "reaching gain K2 of S2", unit="rad/s^2", low=0.0, high=1e8))
    phi1: float = field(default=0.112, metadata=spec(
        "boundary-layer width of S1", unit="m/s", low=1e-12, high=1e6))
    phi2: float = field(default=0.1, metadata=spec(
        "boundary-layer width of S2", unit="rad/s", low=1e-12, high=1e6))
    switching: str = field(default="saturation", metadata=spec(
        "switching function: 'saturation' sat(S/phi) (boundary layer) or 'sign' sgn(S)"
        " (the paper's eq. 11, chatters)", choices=SWITCHING_LAWS))
    feedback_source: str = field(default="true_state", metadata=spec(
        "what the law measures: the true state (as in the paper) or the two emulated scales",
        choices=FEEDBACK_SOURCES))
    force_limit_n: float = field(default=300.0, metadata=spec(
        "the force command of each motor is clipped to +- this", unit="N", low=0.0, high=1e7))
    allow_unstable_design: bool = field(default=False, metadata=spec(
        "run a design that fails its checks (recorded as a warning)"))
    design_model: PlatformParameters = field(default_factory=PlatformParameters, metadata=spec(
        "the controller's own copy of the plant parameters (its design model; differ from the"
        " plant's to study mismatch)"))
    excitation: Excitation = field(default_factory=Excitation, metadata=spec(
        "injected test signal (identification): added to the force command"))

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.excitation.injection != "force":
            raise ValueError(f"excitation.injection: the SMC has no velocity or position"
                             f" command; {self.excitation.injection!r} needs 'force'")

    @property
    def sliding_poles(self) -> np.ndarray:
        return np.array([self.sliding_pole_travel, self.sliding_pole_yaw])

    @property
    def gains(self) -> np.ndarray:
        return np.array([self.k1, self.k2])

    @property
    def boundary_layer(self) -> np.ndarray:
        return np.array([self.phi1, self.phi2])


def _sliding_surface(poles: np.ndarray) -> np.ndarray:
    """H = [Lambda, I] in the order [y, v, xi, w], ``Lambda = -diag(poles)``.

    Pole placement of the reduced (sliding) dynamics: with q = (y, xi) and S = q' + Lambda q,
    S = 0 leaves ``q' = -Lambda q``, whose poles are the requested ones.
    """
    return np.array([[-poles[0], 1.0, 0.0, 0.0], [0.0, 0.0, -poles[1], 1.0]])


@dataclass(frozen=True)
class SmcDesign:
    """An SMC design and its checks against an evaluation plant (all numbers computed).

    Attributes
    ----------
    h, hb, hb_inverse : (2, 4), (2, 2), (2, 2) arrays
    gains, boundary_layer, requested_poles : (2,) arrays  (K_i, phi_i, p_i)
    switching : str
    model_matrices : tuple of three (4, 4) arrays
        The design model's A for sgn(v xi) = -1, 0, +1.
    equivalent_eigenvalues : (4,) complex
        Eigenvalues of ``A - B (HB)^-1 H A`` (design model, sgn 0).
    sliding_eigenvalues, reaching_eigenvalues : (2,) complex
        Those whose eigenvectors lie in S = 0, and the other two: always zero, since
        ``H (A - B (HB)^-1 H A) = 0`` (notes typo 7); the paper's "Hurwitz" cannot hold.
    friction_bound : (2,)
        ``|(H B d)_i|`` for the evaluation plant's matched Coulomb friction d.
    reaching_margin : (2,)
        ``(M K)_ii - sum_{j != i} |M_ij| K_j - |(H B d)_i|`` with ``M = H B_plant (H B_model)^-1``
        (= K_i - |(H B d)_i| without mismatch); > 0 for the reaching condition.
    boundary_layer_poles : (2,)
        ``-K_i / phi_i``, where the two zeros move inside the layer.
    layer_gain : (2, 4)
        The law linearised inside the layer about x_ref = 0: ``u = -G x``,
        ``G = (HB)^-1 (H A + K phi^-1 H)``.
    layer_poles : (4,) complex
        Eigenvalues of ``A_plant - B_plant G``.
    bearing_yaw_stiffness, control_yaw_stiffness, net_yaw_stiffness : float
        Restoring yaw stiffness (N m/rad, > 0 restores) of the bearings (-k_e), of the law in
        the layer (negative: H A x cancels most of the bearings', notes 3(b)) and their sum.
    destabilising_k_e_error : float
        Relative error of the model's k_e (> 0: |k_e| over-estimated) at which the net yaw
        stiffness reaches zero.
    """

    h: np.ndarray
    hb: np.ndarray
    hb_inverse: np.ndarray
    gains: np.ndarray
    boundary_layer: np.ndarray
    requested_poles: np.ndarray
    switching: str
    model_matrices: tuple[np.ndarray, np.ndarray, np.ndarray]
    equivalent_eigenvalues: np.ndarray
    sliding_eigenvalues: np.ndarray
    reaching_eigenvalues: np.ndarray
    friction_bound: np.ndarray
    reaching_margin: np.ndarray
    boundary_layer_poles: np.ndarray
    layer_gain: np.ndarray
    layer_poles: np.ndarray
    bearing_yaw_stiffness: float
    control_yaw_stiffness: float
    net_yaw_stiffness: float
    destabilising_k_e_error: float

    def state_matrix(self, sign_v_xi: float) -> np.ndarray:
        """The design model's A for sgn(v xi) in {-1, 0, +1}."""
        return self.model_matrices[int(np.sign(sign_v_xi)) + 1]

    @property
    def sliding_stable(self) -> bool:
        return bool(np.all(self.sliding_eigenvalues.real < 0.0))

    @property
    def reaches(self) -> bool:
        return bool(np.all(self.reaching_margin > 0.0))

    @property
    def layer_stable(self) -> bool:
        return bool(np.all(self.layer_poles.real < 0.0))

    @property
    def is_stable(self) -> bool:
        """Stable sliding dynamics, positive reaching margins and, with a boundary layer, a
        stable linearised loop inside it."""
        layer_ok = self.layer_stable or self.switching == "sign"
        return self.sliding_stable and self.reaches and layer_ok

    def problems(self) -> list[str]:
        """What fails, in words (empty for a stable design)."""
        out = []
        if not self.sliding_stable:
            out.append(f"sliding dynamics unstable: {_complex_list(self.sliding_eigenvalues)}")
        if not self.reaches:
            out.append(f"reaching margin not positive: {_list(self.reaching_margin)}")
        if self.switching == "saturation" and not self.layer_stable:
            out.append(f"linearised loop in the boundary layer unstable: "
                       f"{_complex_list(self.layer_poles)}")
        return out

    def report(self) -> str:
        """A printable summary of the design and its checks."""
        g = self.layer_gain
        lines = [
            "SMC design",
            f"  H = {np.array2string(self.h, precision=4)}",
            f"  K = diag({_list(self.gains)}), phi = ({_list(self.boundary_layer)}),"
            f" switching = {self.switching}",
            f"  HB = {np.array2string(self.hb, precision=4)}"
            f" (condition number {np.linalg.cond(self.hb):.3g})",
            f"  eig(A - B(HB)^-1 HA): sliding {_complex_list(self.sliding_eigenvalues)}"
            f" (requested {_list(self.requested_poles)}),"
            f" reaching directions {_complex_list(self.reaching_eigenvalues)} (always 0)",
            f"  reaching: |HBd| = ({_list(self.friction_bound)}),"
            f" margin = ({_list(self.reaching_margin)})",
            f"  boundary layer{' (unused: sign switching)' if self.switching == 'sign' else ''}:"
            f" -K/phi = ({_list(self.boundary_layer_poles)}) rad/s;"
            f" linearised closed loop poles {_complex_list(self.layer_poles)}",
            f"  layer gains u = -G x: travel stiffness sum G[:,0] = {g[:, 0].sum():.6g} N/m,"
            f" damping sum G[:,1] = {g[:, 1].sum():.6g} N s/m",
            f"    per motor PK1V-like ({_list(g[:, 0])}) N/m,"
            f" PK2V-like ({_list(-g[:, 1])}) N s/m",
            f"  yaw stiffness (restoring > 0): bearings {self.bearing_yaw_stiffness:.6g},"
            f" law {self.control_yaw_stiffness:.6g}, net {self.net_yaw_stiffness:.6g} N m/rad;"
            f" a {100 * self.destabilising_k_e_error:.3g} % error in the model's k_e zeroes it",
            f"  stable: {self.is_stable}" + "".join(f"\n  PROBLEM: {p}" for p in self.problems()),
        ]
        return "\n".join(lines)


def _list(values) -> str:
    return ", ".join(f"{v:.6g}" for v in values)


def _complex_list(values) -> str:
    return "[" + ", ".join(f"{v.real:.6g}{v.imag:+.6g}j" if v.imag else f"{v.real:.6g}"
                           for v in np.sort_complex(values)) + "]"


def _layer_loop(a_model: np.ndarray, hb_inverse: np.ndarray, h: np.ndarray,
                layer_slope: np.ndarray, a_plant: np.ndarray,
                b_plant: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, A_plant - B_plant G) of the law linearised in the layer, ``layer_slope = K/phi``."""
    gain = hb_inverse @ (h @ a_model + np.diag(layer_slope) @ h)
    return gain, a_plant - b_plant @ gain


def design_smc(platform: PlatformParameters, params: SmcParameters) -> SmcDesign:
    """Design the SMC on ``params.design_model`` and check it against ``platform``.

    ``platform`` is the plant the design is evaluated on (friction, the linearised loop, the
    yaw stiffness); pass ``params.design_model`` for the nominal checks, another plant to
    study mismatch (e.g. a catalogue k_t in the model, notes 3(b)). ValueError if HB is
    singular.
    """
    model = AnalyticalPlatform(params.design_model)
    a_model, b_model = model.state_matrices(0.0)
    matrices = tuple(model.state_matrices(sign)[0] for sign in (-1.0, 0.0, 1.0))
    plant = AnalyticalPlatform(platform)
    a_plant, b_plant = plant.state_matrices(0.0)
    h = _sliding_surface(params.sliding_poles)
    hb = h @ b_model
    if not np.isfinite(np.linalg.cond(hb)) or np.linalg.cond(hb) > 1e12:
        raise ValueError(f"HB = {hb.tolist()} is singular: the inputs cannot steer S")
    hb_inverse = np.linalg.inv(hb)

    equivalent = a_model - b_model @ hb_inverse @ h @ a_model
    values, vectors = np.linalg.eig(equivalent)
    off_surface = np.linalg.norm(h @ vectors, axis=0) / np.linalg.norm(vectors, axis=0)
    order = np.argsort(off_surface)
    sliding, reaching = values[order[:2]], values[order[2:]]

    coupling = h @ b_plant @ hb_inverse
    friction_bound = np.abs(h @ b_plant @ plant.matched_friction(1.0))
    off_diagonal = np.abs(coupling - np.diag(np.diag(coupling)))
    margin = np.diag(coupling) * params.gains - off_diagonal @ params.gains - friction_bound

    slope = params.gains / params.boundary_layer
    gain, closed = _layer_loop(a_model, hb_inverse, h, slope, a_plant, b_plant)
    iz = platform.yaw_inertia_kg_m2
    bearing = -iz * a_plant[_YAW_ROW, _YAW_COLUMN]
    net = -iz * closed[_YAW_ROW, _YAW_COLUMN]
    a_scaled = a_model.copy()
    a_scaled[_YAW_ROW, _YAW_COLUMN] *= 2.0  # a +100 % k_e error; the net stiffness is affine
    net_doubled = -iz * _layer_loop(a_scaled, hb_inverse, h, slope, a_plant,
                                    b_plant)[1][_YAW_ROW, _YAW_COLUMN]
    change = net_doubled - net
    critical = -net / change if change != 0.0 else np.inf

    return SmcDesign(
        h=h, hb=hb, hb_inverse=hb_inverse, gains=params.gains,
        boundary_layer=params.boundary_layer, requested_poles=params.sliding_poles,
        switching=params.switching, model_matrices=matrices,
        equivalent_eigenvalues=values, sliding_eigenvalues=sliding,
        reaching_eigenvalues=reaching, friction_bound=friction_bound, reaching_margin=margin,
        boundary_layer_poles=-slope, layer_gain=gain, layer_poles=np.linalg.eigvals(closed),
        bearing_yaw_stiffness=float(bearing), control_yaw_stiffness=float(net - bearing),
        net_yaw_stiffness=float(net), destabilising_k_e_error=float(critical))


def sign(value):
    """``np.sign`` of one float: 0 for either zero, NaN for NaN."""
    return 1.0 if value > 0.0 else -1.0 if value < 0.0 else 0.0 if value == 0.0 else value


def row_times(row, a, b, c, d):
    """``row @ [a, b, c, d]``, summed in that order."""
    return row[0] * a + row[1] * b + row[2] * c + row[3] * d


class SmcLaw(LawPeriod):
    """The tracking SMC of the module docstring, one period at a time: the last S, its
    constants (``configure``) and its period (``step``); typed by ``smc.pxd``."""

    def __init__(self, previous):
        self.previous = previous  # the feedback's memory
        self.feedback = np.zeros(8)
        self.sliding_1 = self.sliding_2 = 0.0

    def configure(self, design, params, period_s):
        """H, H A for sgn(v xi) = -1, 0, +1, (HB)^-1, phi_i, K_i, the switching function, the
        force limit and the feedback's constants, from the next period on."""
        model = params.design_model
        self.h = np.ascontiguousarray(design.h, dtype=float)
        self.ha = np.ascontiguousarray(np.stack([design.h @ a for a in design.model_matrices]),
                                       dtype=float)
        self.hb_inverse = np.ascontiguousarray(design.hb_inverse, dtype=float)
        self.phi_1, self.phi_2 = design.boundary_layer.tolist()
        self.k_1, self.k_2 = design.gains.tolist()
        self.saturation = params.switching == "saturation"
        self.limit = params.force_limit_n
        self.from_scales = params.feedback_source == "scales"
        self.d1, self.d2, self.period = model.d1_m, model.d2_m, period_s

    @cython.locals(y=cython.double, v=cython.double, xi=cython.double, w=cython.double,
                   s1=cython.double, s2=cython.double, switch1=cython.double,
                   switch2=cython.double, product=cython.double, model=cython.Py_ssize_t,
                   u1=cython.double, u2=cython.double)
    def step(self, position, velocity, reference, injected, out):
        """One period (``LawPeriod.step``): ``u = (HB)^-1 (H x_ref' - H A x - K sat(S/phi))``
        plus the injected excitation, clipped."""
        feedback = self.feedback
        feedback_values(self.from_scales, self.d1, self.d2, self.period, position, velocity,
                        self.previous, feedback)
        y, v, xi, w = feedback[0], feedback[1], feedback[2], feedback[3]
        h, ha, hb_inverse = self.h, self.ha, self.hb_inverse
        s1 = row_times(h[0], y - reference[0], v - reference[2], xi - reference[1],
                       w - reference[3])
        s2 = row_times(h[1], y - reference[0], v - reference[2], xi - reference[1],
                       w - reference[3])
        if self.saturation:
            switch1 = clip(s1 / self.phi_1, -1.0, 1.0)
            switch2 = clip(s2 / self.phi_2, -1.0, 1.0)
        else:
            switch1, switch2 = sign(s1), sign(s2)
        product = v * xi  # A(sgn(v xi))
        model = 2 if product > 0.0 else 0 if product < 0.0 else 1
        u1 = (row_times(h[0], reference[2], reference[4], reference[3], reference[5])
              - row_times(ha[model, 0], y, v, xi, w) - self.k_1 * switch1)
        u2 = (row_times(h[1], reference[2], reference[4], reference[3], reference[5])
              - row_times(ha[model, 1], y, v, xi, w) - self.k_2 * switch2)
        out[0] = (hb_inverse[0, 0] * u1 + hb_inverse[0, 1] * u2) + injected[0]
        out[1] = (hb_inverse[1, 0] * u1 + hb_inverse[1, 1] * u2) + injected[1]
        if not finite_pair(out):
            return NON_FINITE_FORCE
        self.sliding_1, self.sliding_2 = s1, s2
        out[0] = clip(out[0], -self.limit, self.limit)
        out[1] = clip(out[1], -self.limit, self.limit)
        return FORCES


class SlidingModeController:
    """The tracking SMC of the module docstring, run once per control period.

    Parameters
    ----------
    params : SmcParameters
    period_s : float
        Control period (s), for the scales' velocity differencing.

    Raises ValueError if the design fails its checks (``SmcDesign.is_stable``) unless
    ``allow_unstable_design``; then the problem is recorded in ``warnings``. ``design`` holds
    the checks, ``sliding_variable`` the last S.
    """

    def __init__(self, params: SmcParameters, period_s: float):
        model = params.design_model
        self._feedback = FeedbackEstimator(params.feedback_source, model.d1_m, model.d2_m,
                                           period_s)
        self.period_s = float(period_s)
        self.law = SmcLaw(self._feedback.previous)
        self.warnings: list[str] = []
        self.set_parameters(params)
        self.reset()

    def reset(self) -> None:
        """Forget the last scale sample and the last S."""
        self._feedback.reset()
        self.law.sliding_1 = self.law.sliding_2 = 0.0

    @property
    def sliding_variable(self) -> np.ndarray:
        """The last S (2,)."""
        return np.array([self.law.sliding_1, self.law.sliding_2])

    @property
    def excitation(self) -> ExcitationSignal | None:
        """The injected test signal, None if there is none."""
        return self._excitation if self.parameters.excitation.is_active else None

    def set_parameters(self, params: SmcParameters) -> None:
        """New design from the next period on, keeping the feedback's differencing memory.

        ValueError (old design kept) if the new one fails its checks and is not allowed.
        """
        if not isinstance(params, SmcParameters):
            raise ValueError(f"parameters: need SmcParameters, got {type(params).__name__}")
        design = design_smc(params.design_model, params)
        warning = design_warning(design.is_stable, params.allow_unstable_design,
                                 "SMC design fails its checks: " + "; ".join(design.problems()))
        if warning:
            self.warnings.append(warning)
        self._feedback.configure(params.feedback_source, params.design_model.d1_m,
                                 params.design_model.d2_m)
        self._excitation = ExcitationSignal(params.excitation)
        self.law.configure(design, params, self.period_s)
        self.design, self.parameters = design, params

    def compute(self, measurement, reference: ReferenceSample) -> np.ndarray:
        """Motor forces (2,) N, clipped to the force limit; ValueError if not finite.

        By ``SmcLaw.step``, which the in-process loop steps too.
        """
        out = np.empty(2)
        return kernel_forces(self.law.step(*kernel_inputs(measurement, reference,
                                                          self.excitation), out), out)
