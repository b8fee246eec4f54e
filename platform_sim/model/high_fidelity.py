"""The high-fidelity ("solid model") plant: a 6-DOF rigid platform on eight spring-dampers.

The stand-in for the paper's Working Model simulation (notes section 2): the platform as a
rigid body with all six degrees of freedom, mass and inertia from its dimensions, on four
bearing blocks with a lateral and a vertical spring-damper each, per-block friction driven by
each block's normal loads, air resistance, a structural mode, and the heights (Abbe offsets)
that couple the travel into the other axes. Small angles: the dynamics are linear except for
friction, which is what ``integrator.PiecewiseExactIntegrator`` exploits.

Generalised coordinates ``q = [x, y, z, roll, pitch, yaw]`` (roll about x, pitch about y, yaw
about z, contract.py), displacements from the static equilibrium under gravity, then the
modal coordinate r of the structural mode (if its modal mass is > 0); the state is
``[q, r, q', r']``. Disturbance inputs ``d = [F_tool (3), a_base (3)]``: the process force at
the tool point (N) and the machine base's acceleration (m/s^2), in x, y, z.
"""
import numpy as np

from platform_sim.contract import AXIS_NAMES, STATE_JOINTS
from platform_sim.model.analytical import FRICTION_LAWS, SMOOTH_FRICTION_VELOCITY_M_S
from platform_sim.model.integrator import LinearPlant
from platform_sim.model.parameters import PlatformParameters

RIGID_DOF = 6
# STATE_JOINTS' six platform joints in terms of q (the two scales are computed rows).
JOINT_COORDINATE = {"platform_y": 1, "platform_yaw": 5, "platform_x": 0, "platform_z": 2,
                    "platform_roll": 3, "platform_pitch": 4}


def point_jacobian(point: np.ndarray) -> np.ndarray:
    """(3, 6) displacement of a body point per unit q: ``t + theta x p = [I, -[p]x] q``."""
    px, py, pz = point
    return np.array([[1.0, 0.0, 0.0, 0.0, pz, -py],
                     [0.0, 1.0, 0.0, -pz, 0.0, px],
                     [0.0, 0.0, 1.0, py, -px, 0.0]])


class HighFidelityPlatform:
    """Linear 6-DOF bearing dynamics, a structural mode, and per-rail friction.

    Notes
    -----
    ``M q'' + C q' + K q = Q``, with

    - ``M = [[M_b, m_r J_r^T], [m_r J_r, m_r]]``, ``M_b = diag(m, m, m, Ix, Iy, Iz)``
      (plate and payload), J_r the mode's attachment point motion along its axis (an
      effective modal mass: with r = 0 the body is exactly the plate and payload);
    - ``K = sum_i k_t J_x,i^T J_x,i + k_v J_z,i^T J_z,i`` over the blocks at
      ``(x_i, y_i, bearing_height)``, J_x,i, J_z,i the rows of ``point_jacobian``, plus
      ``m_r (2 pi f_r)^2`` on r; C likewise with the block dampers, ``2 zeta m_r 2 pi f_r`` on r,
      and the air damping b on the three translations;
    - motor k's force ``F_k`` along y at ``(-d1 or +d2, 0, motor_height)``, the process force
      at ``(0, 0, tool_height)``, the base acceleration as the inertial force ``-M S a_base``
      (S selects the translations).

    Friction: the blocks of one rail share their sliding velocity (the rail point's y-velocity,
    ``v + x_rail w_z - z_b w_x``) and, since a force along y at ``(x, y, z)`` has moments
    ``(-z F, 0, x F)`` whatever y is, only each rail's total friction matters. Its sliding
    capacity is ``mu_s sum_{i on rail} (|N_v,i| + |N_l,i|)`` (notes section 1: this sum, not a
    Euclidean one, gives the paper's k_r and k_m), N the elastic loads including the static
    weight share; the static capacity is ``breakaway_friction_factor`` times that. Stick is
    rigid (no pre-sliding compliance of the balls): a sticking rail also absorbs the platform's
    rocking, so a force step breaks away a few per cent below the static level.

    With the defaults the undamped modes are at 197 (yaw), 307 (roll), 334 (x with pitch,
    through the blocks' height), 466 (bounce), 583 (pitch with x) and 646 Hz (the structural
    mode on the free platform), with 2-8 % damping; the x-free yaw stiffness is
    ``k_t (sum y_i^2 - (sum y_i)^2 / 4)`` = 76 800 N m/rad against the analytical -k_e = 77 232.
    """

    def __init__(self, params: PlatformParameters):
        self.params = p = params
        self.n_dof = n_dof = RIGID_DOF + int(p.resonance_modal_mass_kg > 0.0)
        blocks = np.column_stack([p.block_positions_m, np.full(4, p.bearing_height_m)])
        self.block_lateral = np.array([point_jacobian(b)[0] for b in blocks])  # (4, 6)
        self.block_vertical = np.array([point_jacobian(b)[2] for b in blocks])
        self.rail_points = np.column_stack([blocks[::2, 0], np.full(2, p.block_centre_offset_y_m),
                                            np.full(2, p.bearing_height_m)])
        self.mass_matrix, self.stiffness_matrix, self.damping_matrix = self._assemble()

        def generalised(rows_6: np.ndarray) -> np.ndarray:
            """Pad (k, 6) rows on q with zeros for the modal coordinate."""
            return np.hstack([rows_6, np.zeros((rows_6.shape[0], n_dof - RIGID_DOF))])

        translations = generalised(np.eye(3, RIGID_DOF)).T  # (n_dof, 3)
        motors = np.array([[-p.d1_m, 0.0, p.motor_height_m], [p.d2_m, 0.0, p.motor_height_m]])
        scales = np.array([[-p.d1_m, 0.0, p.scale_height_m], [p.d2_m, 0.0, p.scale_height_m]])
        tool = point_jacobian(np.array([0.0, 0.0, p.tool_height_m]))
        along_y = generalised(np.array([point_jacobian(m)[1] for m in motors]))
        rails_along_y = generalised(np.array([point_jacobian(r)[1] for r in self.rail_points]))
        inertial = -self.mass_matrix @ translations
        disturbance = np.hstack([generalised(tool).T, inertial])

        # Elastic block loads (4 vertical, then 4 lateral), N: -k J q, plus the static share.
        loads = -np.concatenate([p.vertical_stiffness_n_m * self.block_vertical,
                                 p.lateral_stiffness_n_m * self.block_lateral])
        self.equilibrium = np.linalg.lstsq(self.stiffness_matrix,
                                           inertial @ np.array([0.0, 0.0, p.gravity_m_s2]),
                                           rcond=None)[0]  # y is free: the min-norm solution
        static_loads = loads @ self.equilibrium[:RIGID_DOF]
        static_loads[np.abs(static_loads) < 1e-12 * max(p.weight_n, 1.0)] = 0.0  # round-off
        self.static_vertical_loads_n, self.static_lateral_loads_n = np.split(static_loads, 2)

        inverse_mass = np.linalg.inv(self.mass_matrix)

        def velocity_input(forces: np.ndarray) -> np.ndarray:
            """State input of generalised forces: they accelerate, x' = [0; M^-1 Q]."""
            return np.vstack([np.zeros_like(forces), inverse_mass @ forces])

        def on_positions(rows: np.ndarray) -> np.ndarray:
            return np.hstack([generalised(rows), np.zeros((rows.shape[0], n_dof))])

        def on_velocities(rows: np.ndarray) -> np.ndarray:
            return np.hstack([np.zeros((rows.shape[0], n_dof)), generalised(rows)])

        joint_rows = np.eye(RIGID_DOF)[[JOINT_COORDINATE[j] for j in STATE_JOINTS[:6]]]
        measured = np.vstack([joint_rows, [point_jacobian(s)[1] for s in scales]])
        rail_of_block = np.repeat(np.eye(2), 2, axis=1)  # block i runs on rail i // 2
        self.linear_plant = LinearPlant(
            state=np.block([[np.zeros((n_dof, n_dof)), np.eye(n_dof)],
                            [-inverse_mass @ self.stiffness_matrix,
                             -inverse_mass @ self.damping_matrix]]),
            force=velocity_input(along_y.T),
            disturbance=velocity_input(disturbance),
            friction=velocity_input(rails_along_y.T),
            sliding_velocity=on_velocities(rails_along_y[:, :RIGID_DOF]),
            friction_load=on_positions(loads),
            friction_load_offset=static_loads,
            friction_contact=np.arange(2),
            friction_base=np.zeros(2),
            friction_load_gain=p.mu_s * np.hstack([rail_of_block, rail_of_block]),
            stick_input=np.arange(2),
            breakaway_factor=p.breakaway_friction_factor,
            output=np.vstack([on_positions(measured), on_velocities(measured)]),
        )

    def _assemble(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M, K, C over ``[q, r]`` (see the class notes)."""
        p, n_dof = self.params, self.n_dof
        mass, stiffness, damping = (np.zeros((n_dof, n_dof)) for _ in range(3))
        mass[:RIGID_DOF, :RIGID_DOF] = np.diag(np.concatenate([np.full(3, p.mass_kg),
                                                               p.inertia_kg_m2]))
        for rows, k, c in ((self.block_lateral, p.lateral_stiffness_n_m, p.lateral_damping_n_s_m),
                           (self.block_vertical, p.vertical_stiffness_n_m,
                            p.vertical_damping_n_s_m)):
            stiffness[:RIGID_DOF, :RIGID_DOF] += k * rows.T @ rows
            damping[:RIGID_DOF, :RIGID_DOF] += c * rows.T @ rows
        damping[:3, :3] += p.air_damping_n_s_m * np.eye(3)
        if n_dof > RIGID_DOF:
            m_r, omega_r = p.resonance_modal_mass_kg, 2.0 * np.pi * p.resonance_frequency_hz
            attachment = point_jacobian(np.array([0.0, 0.0, p.resonance_height_m]))
            along = attachment[AXIS_NAMES.index(p.resonance_axis)]
            mass[:RIGID_DOF, RIGID_DOF] = mass[RIGID_DOF, :RIGID_DOF] = m_r * along
            mass[RIGID_DOF, RIGID_DOF] = m_r
            stiffness[RIGID_DOF, RIGID_DOF] = m_r * omega_r ** 2
            damping[RIGID_DOF, RIGID_DOF] = 2.0 * p.resonance_damping_ratio * m_r * omega_r
        return mass, stiffness, damping

    @property
    def n_states(self) -> int:
        return 2 * self.n_dof

    def position_index(self, joint: str) -> int:
        """Index of a platform joint's position in the state ``[q, r, q', r']``."""
        return JOINT_COORDINATE[joint]

    def velocity_index(self, joint: str) -> int:
        return self.n_dof + JOINT_COORDINATE[joint]

    def derivative(self, x: np.ndarray, u: np.ndarray, friction: str = "coulomb",
                   disturbance: np.ndarray | None = None,
                   velocity_scale_m_s: float = SMOOTH_FRICTION_VELOCITY_M_S) -> np.ndarray:
        """x' for applied motor forces u (2,) and disturbances d (6,), friction while sliding.

        ``coulomb``: each rail's friction is ``-sgn(s_j) capacity_j`` (0 at s_j = 0, where the
        sampled model's stick rule takes over); ``smooth``: ``-tanh(s_j / v_s) capacity_j``.
        """
        if friction not in FRICTION_LAWS:
            raise ValueError(f"friction: {friction!r} is not one of {', '.join(FRICTION_LAWS)}")
        lp = self.linear_plant
        sliding = lp.sliding_velocity @ x
        direction = (np.sign(sliding) if friction == "coulomb"
                     else np.tanh(sliding / velocity_scale_m_s))
        xdot = lp.state @ x + lp.force @ u + lp.friction @ lp.sliding_friction(x, direction)
        if disturbance is not None:
            xdot += lp.disturbance @ disturbance
        return xdot
