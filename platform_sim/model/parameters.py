"""Physical parameters of the platform and of its servo drives.

Every field carries ``spec(...)`` metadata, so the same dataclass validates itself and becomes
the ROS parameter set of the plant node one-to-one. Mass and inertia are not fields: they follow
from the plate's dimensions and material plus the payload, so that a loading test changes both
consistently (paper section 7).

Frame (contract.py): x across the rails, y along the travel, z up, origin at the platform's
centroid in its home position. The defaults reproduce the checked parameter set of
``shared/notes/model-notes.md`` section 3: m = 7.0 kg, Iz = 0.05 kg m^2, k_e = -77 200 N m/rad.
"""
from dataclasses import dataclass, field

import numpy as np

from platform_sim.contract import AXIS_NAMES
from platform_sim.parameter_spec import spec, validate_fields


@dataclass(frozen=True)
class PlatformParameters:
    """The moving platform on its four bearing blocks, and the structure it carries.

    Notes
    -----
    The plate is a uniform box ``plate_length_x_m x plate_length_y_m x plate_thickness_m`` of
    density ``plate_density_kg_m3``; the payload is spread uniformly over the plate's footprint
    at the centroid's height (a workpiece on a fixture), so it scales the plate's inertia about
    z and adds ``m_p a^2 / 12`` terms about x and y but no height term. A 0.207 m square steel
    plate 20.8 mm thick gives m = 6.996 kg and Iz = m (a^2 + b^2) / 12 = 0.04997 kg m^2.

    Bearing block i sits at ``(xc +- hx, yc +- hy)`` relative to the centroid (the notes' layout,
    ``xc = block_centre_offset_x_m`` etc.), at the height ``bearing_height_m`` where its eight
    springs (one lateral, along x, and one vertical per block) act. The rails run along y;
    there is no spring along y, only friction.

    The structural mode (a tool-holder or fixture mode) is a modal mass on a spring-damper
    attached at ``(0, 0, resonance_height_m)`` that moves along ``resonance_axis``. Its modal
    mass is part of the total mass and inertia (an effective modal mass, see
    ``resonance_participation``): with the mode frozen the body is the plate plus payload, so
    that below the mode's frequency the analytical model is its reduction.
    """

    plate_length_x_m: float = field(default=0.207, metadata=spec(
        "plate length across the rails (x)", unit="m", low=0.01, high=5.0))
    plate_length_y_m: float = field(default=0.207, metadata=spec(
        "plate length along the travel (y)", unit="m", low=0.01, high=5.0))
    plate_thickness_m: float = field(default=0.0208, metadata=spec(
        "plate thickness (z)", unit="m", low=0.001, high=1.0))
    plate_density_kg_m3: float = field(default=7850.0, metadata=spec(
        "density of the plate's material (steel 7850, aluminium 2700)", unit="kg/m^3",
        low=100.0, high=25000.0))
    payload_mass_kg: float = field(default=0.0, metadata=spec(
        "payload (workpiece) mass, spread over the plate's footprint; the paper's loading tests",
        unit="kg", low=0.0, high=1000.0))
    d1_m: float = field(default=0.046, metadata=spec(
        "distance from motor 1's force line to the centroid (motor 1 at x = -d1)", unit="m",
        low=-1.0, high=1.0))
    d2_m: float = field(default=0.054, metadata=spec(
        "distance from motor 2's force line to the centroid (motor 2 at x = +d2)", unit="m",
        low=-1.0, high=1.0))
    block_half_span_x_m: float = field(default=0.06, metadata=spec(
        "half the distance between the two rails (x)", unit="m", low=1e-3, high=2.0))
    block_half_span_y_m: float = field(default=0.04, metadata=spec(
        "half the distance between the two blocks on a rail (y)", unit="m", low=1e-3, high=2.0))
    block_centre_offset_x_m: float = field(default=0.004, metadata=spec(
        "x of the block layout's centre relative to the centroid (the notes' xc)", unit="m",
        low=-1.0, high=1.0))
    block_centre_offset_y_m: float = field(default=0.003, metadata=spec(
        "y of the block layout's centre relative to the centroid (the notes' yc)", unit="m",
        low=-1.0, high=1.0))
    lateral_stiffness_n_m: float = field(default=1.2e7, metadata=spec(
        "lateral (x) stiffness of one bearing block, effective (carriage and plate compliance);"
        " the paper's k_t", unit="N/m", low=1.0, high=1e10))
    vertical_stiffness_n_m: float = field(default=1.5e7, metadata=spec(
        "vertical (z) stiffness of one bearing block, effective", unit="N/m", low=1.0,
        high=1e10))
    lateral_damping_n_s_m: float = field(default=600.0, metadata=spec(
        "lateral damping of one bearing block (400-800 gives 2-4 % modal damping)",
        unit="N s/m", low=0.0, high=1e6))
    vertical_damping_n_s_m: float = field(default=600.0, metadata=spec(
        "vertical damping of one bearing block", unit="N s/m", low=0.0, high=1e6))
    mu_s: float = field(default=0.003, metadata=spec(
        "sliding (Coulomb) friction coefficient of a block, on |N_vertical| + |N_lateral|",
        low=0.0, high=1.0))
    breakaway_friction_factor: float = field(default=1.2, metadata=spec(
        "static over sliding friction: a sticking block breaks away at this times mu_s |N|",
        low=1.0, high=10.0))
    air_damping_n_s_m: float = field(default=1.0, metadata=spec(
        "air resistance on the centroid's translation (the paper's b)", unit="N s/m", low=0.0,
        high=1e4))
    gravity_m_s2: float = field(default=9.81, metadata=spec(
        "gravitational acceleration", unit="m/s^2", low=0.0, high=100.0))
    bearing_height_m: float = field(default=-0.035, metadata=spec(
        "height of the blocks' spring and friction line relative to the centroid", unit="m",
        low=-1.0, high=1.0))
    motor_height_m: float = field(default=-0.015, metadata=spec(
        "height of the motors' force line relative to the centroid (Abbe offset)", unit="m",
        low=-1.0, high=1.0))
    scale_height_m: float = field(default=-0.01, metadata=spec(
        "height of the linear scales' read heads relative to the centroid (Abbe offset)",
        unit="m", low=-1.0, high=1.0))
    tool_height_m: float = field(default=0.05, metadata=spec(
        "height of the tool (grinding) contact point relative to the centroid", unit="m",
        low=-1.0, high=1.0))
    resonance_modal_mass_kg: float = field(default=0.5, metadata=spec(
        "modal mass of the structural mode (part of the total mass)", unit="kg", low=0.0,
        high=1000.0))
    resonance_frequency_hz: float = field(default=600.0, metadata=spec(
        "natural frequency of the structural mode on a fixed platform", unit="Hz", low=1.0,
        high=1e5))
    resonance_damping_ratio: float = field(default=0.02, metadata=spec(
        "damping ratio of the structural mode", low=0.0, high=2.0))
    resonance_height_m: float = field(default=0.05, metadata=spec(
        "height of the structural mode's attachment point relative to the centroid", unit="m",
        low=-1.0, high=1.0))
    resonance_axis: str = field(default="travel", metadata=spec(
        "direction in which the structural mode's modal mass moves (x, y, z of the frame)",
        choices=AXIS_NAMES))
    travel_limit_m: float = field(default=0.05, metadata=spec(
        "travel limit |y| of the centroid; beyond it the plant faults", unit="m", low=1e-4,
        high=10.0))

    def __post_init__(self) -> None:
        validate_fields(self)
        if not self.d1_m + self.d2_m > 0.0:
            raise ValueError(f"d1_m: d1_m + d2_m must be > 0 (motor 1 on the -x side, motor 2 on"
                             f" the +x side), got {self.d1_m} + {self.d2_m}")
        if abs(self.block_centre_offset_x_m) >= self.block_half_span_x_m:
            raise ValueError(f"block_centre_offset_x_m: the centroid must lie between the rails,"
                             f" |{self.block_centre_offset_x_m}| >= {self.block_half_span_x_m}")
        if abs(self.block_centre_offset_y_m) >= self.block_half_span_y_m:
            raise ValueError(f"block_centre_offset_y_m: the centroid must lie between the blocks"
                             f" on a rail, |{self.block_centre_offset_y_m}| >="
                             f" {self.block_half_span_y_m}")
        if self.resonance_participation >= 1.0:
            raise ValueError(f"resonance_modal_mass_kg: {self.resonance_modal_mass_kg} kg is more"
                             f" than the platform's effective mass at the attachment point"
                             f" (participation {self.resonance_participation:.3g} >= 1)")

    @property
    def plate_mass_kg(self) -> float:
        return (self.plate_density_kg_m3 * self.plate_length_x_m * self.plate_length_y_m
                * self.plate_thickness_m)

    @property
    def mass_kg(self) -> float:
        """Total moving mass m: plate plus payload (the structural mode's mass included)."""
        return self.plate_mass_kg + self.payload_mass_kg

    @property
    def weight_n(self) -> float:
        """W = m g, the load the blocks carry."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """Principal inertia (Ix, Iy, Iz) of the whole moving body about its centroid.

        Notes
        -----
        Box plate: ``Ix = m_pl (b^2 + t^2)/12``, ``Iy = m_pl (a^2 + t^2)/12``,
        ``Iz = m_pl (a^2 + b^2)/12``, a, b, t the x, y, z lengths; the payload, a sheet over
        the footprint, adds ``m_p b^2/12``, ``m_p a^2/12``, ``m_p (a^2 + b^2)/12``.
        """
        a2, b2, t2 = (self.plate_length_x_m ** 2, self.plate_length_y_m ** 2,
                      self.plate_thickness_m ** 2)
        plate = self.plate_mass_kg / 12.0 * np.array([b2 + t2, a2 + t2, a2 + b2])
        payload = self.payload_mass_kg / 12.0 * np.array([b2, a2, a2 + b2])
        return plate + payload

    @property
    def resonance_participation(self) -> float:
        """``m_r (1/m + h^2/I)``: the modal mass over the body's effective mass at its point.

        Notes
        -----
        The mode is modelled with an effective modal mass: the mass matrix of (rigid motion q,
        modal coordinate r) is ``[[M, m_r J^T], [m_r J, m_r]]``, J the attachment point's motion
        along the axis per unit q. It is positive definite if and only if
        ``m_r J M^-1 J^T < 1``, with ``J M^-1 J^T = 1/m + h^2/I`` (I = Ix for a mode along y,
        Iy along x, no rotation term along z).
        """
        rotation_inertia = {"lateral": self.inertia_kg_m2[1], "travel": self.inertia_kg_m2[0]}
        arm_term = (self.resonance_height_m ** 2 / rotation_inertia[self.resonance_axis]
                    if self.resonance_axis in rotation_inertia else 0.0)
        return self.resonance_modal_mass_kg * (1.0 / self.mass_kg + arm_term)

    @property
    def yaw_inertia_kg_m2(self) -> float:
        """Iz of the analytical model."""
        return float(self.inertia_kg_m2[2])

    @property
    def block_positions_m(self) -> np.ndarray:
        """(4, 2) array of the blocks' (x_i, y_i) relative to the centroid.

        Order: rail 1 (x = xc - hx) at y = yc - hy and yc + hy, then rail 2 (x = xc + hx);
        block i runs on rail ``i // 2``.
        """
        xc, yc = self.block_centre_offset_x_m, self.block_centre_offset_y_m
        hx, hy = self.block_half_span_x_m, self.block_half_span_y_m
        return np.array([[xc - hx, yc - hy], [xc - hx, yc + hy],
                         [xc + hx, yc - hy], [xc + hx, yc + hy]])

    @property
    def k_e(self) -> float:
        """Yaw stiffness of the bearings, ``k_e = -k_t sum y_i^2`` (N m/rad, < 0: restoring)."""
        y = self.block_positions_m[:, 1]
        return -self.lateral_stiffness_n_m * float(np.sum(y ** 2))

    @property
    def k_r(self) -> float:
        """Yaw-induced friction gain, ``k_r = -k_t mu_s sum |y_i|`` (N/rad), paper eq. 5."""
        y = self.block_positions_m[:, 1]
        return -self.lateral_stiffness_n_m * self.mu_s * float(np.sum(np.abs(y)))

    @property
    def k_m(self) -> float:
        """Yaw-induced friction moment gain, ``k_m = -k_t mu_s sum x_i |y_i|`` (N m/rad), eq. 6.

        Zero for a layout symmetric about the centroid; the offset xc makes it non-zero.
        """
        x, y = self.block_positions_m.T
        return -self.lateral_stiffness_n_m * self.mu_s * float(np.sum(x * np.abs(y)))


MAX_DELAY_PERIODS = 2
"""The longest computation delay, in control periods, that the emulated drives hold commands
for (the last two commands sent)."""


@dataclass(frozen=True)
class DriveParameters:
    """The two emulated servo drives and their scales.

    Notes
    -----
    Per motor: the force command is clipped to ``+-force_limit_n`` and passes a first-order
    current-loop lag ``tau F' = F_cmd - F`` with ``tau = 1 / (2 pi f_c)``. The command
    answering the state of ``t_k`` acts from ``t_k + computation_delay_s`` to the next
    command's start, one period later (``split_delay``; at most ``MAX_DELAY_PERIODS``
    periods, checked against the period by the machine). Each scale reads its motor's travel,
    quantised to ``scale_resolution_m``.
    """

    force_limit_n: float = field(default=300.0, metadata=spec(
        "peak force of one motor; the command is clipped to +- this", unit="N", low=1e-3,
        high=1e6))
    current_loop_bandwidth_hz: float = field(default=1000.0, metadata=spec(
        "bandwidth of the current loop, a first-order lag from command to force", unit="Hz",
        low=1.0, high=1e6))
    scale_resolution_m: float = field(default=1e-7, metadata=spec(
        "resolution (quantum) of each linear scale", unit="m", low=1e-12, high=1e-3))
    computation_delay_s: float = field(default=0.0, metadata=spec(
        "time from the state a command answers to the command acting (the drive's computation"
        f" and transfer); at most {MAX_DELAY_PERIODS} control periods (loop.period_s), the"
        " machine refuses more", unit="s", low=0.0, high=1.0))

    def __post_init__(self) -> None:
        validate_fields(self)

    @property
    def current_loop_time_constant_s(self) -> float:
        return 1.0 / (2.0 * np.pi * self.current_loop_bandwidth_hz)

    def split_delay(self, period_s: float) -> tuple[int, float]:
        """``computation_delay_s = m T + r`` as (m whole periods, the switch r into the period).

        In period ``[t_k, t_(k+1))`` command ``u_(k-m-1)`` acts until ``t_k + r``, then
        ``u_(k-m)``. Up to one period m = 0 and r = the delay (one held command, so one period
        is the previous command throughout); beyond it m = 1 and r = delay - T in (0, T] (two
        periods: the command before the previous one throughout). ValueError beyond
        ``MAX_DELAY_PERIODS`` periods: the drive holds only that many commands.
        """
        delay_s = self.computation_delay_s
        if delay_s > MAX_DELAY_PERIODS * period_s:
            raise ValueError(f"computation_delay_s: {delay_s} s is longer than"
                             f" {MAX_DELAY_PERIODS} control periods ({MAX_DELAY_PERIODS} x"
                             f" {period_s} s), the longest delay the drive emulates")
        if delay_s <= period_s:
            return 0, delay_s
        return 1, delay_s - period_s  # exact (Sterbenz): T < delay <= 2 T
