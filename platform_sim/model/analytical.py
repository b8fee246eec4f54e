"""The paper's analytical (design) model of the platform: travel and yaw, with friction.

State ``x = [y, v, xi, w]`` (m, m/s, rad, rad/s), input ``u = [F1, F2]`` (N). This is paper
eq. 8-10 with the typos of ``shared/notes/model-notes.md`` section 1 fixed: the state is
``[y, y', xi, xi']`` (eq. 9 labels it ``[y, xi, y', xi']``, eq. 10 uses undefined c, w), and the
friction terms switch on ``sgn(y' xi)``, not ``sgn(y' xi')`` (eq. 10 and its A).
"""
import numpy as np

from platform_sim.contract import SCALE_1, SCALE_2, YAW, Y
from platform_sim.model.integrator import LinearPlant
from platform_sim.model.parameters import PlatformParameters

SMOOTH_FRICTION_VELOCITY_M_S = 1e-4
"""Velocity scale of the ``smooth`` friction: ``sgn(v)`` becomes ``tanh(v / 1e-4 m/s)``.

At 0.1 mm/s the friction is at 76 % of its Coulomb value; its slope at rest, W mu_s / v_s =
2 kN s/m on 7 kg, is a 3.4 ms time constant, slow enough for any integrator's step control."""

FRICTION_LAWS = ("coulomb", "smooth")


class AnalyticalPlatform:
    """Travel y and yaw xi of a rigid platform on laterally elastic bearings (paper eq. 10).

    Notes
    -----
    ::

        m  v' = F1 + F2 + k_r |xi| sgn(v) - W mu_s sgn(v) - b v
        Iz w' = -d1 F1 + d2 F2 + k_e xi + k_m |xi| sgn(v)

    with ``|xi| sgn(v) = xi sgn(v xi)``, k_e, k_r, k_m from ``PlatformParameters`` (all <= 0)
    and W mu_s sgn(v) split between the motors as d2/(d1+d2), d1/(d1+d2), which makes it a
    matched disturbance: ``x' = A(sgn(v xi)) x + B (u - d(v))``.

    For the sampled model (``linear_plant``) the friction is one contact, the travel, with the
    generalised force ``(F, M)`` on ``(v, w)``: sliding, ``-sgn(v) (c, -k_m |xi|)`` with the
    capacity ``c = W mu_s - k_r |xi|``, which is the model above; stuck, the force that holds
    v = 0, up to c (the paper has no breakaway friction), and no yaw moment (sgn(0) = 0).
    """

    JOINT_COORDINATE = {"platform_y": 0, "platform_yaw": 1}

    def __init__(self, params: PlatformParameters):
        self.params = params
        m, iz = params.mass_kg, params.yaw_inertia_kg_m2
        self.input_matrix = np.array([[0.0, 0.0], [1.0 / m, 1.0 / m], [0.0, 0.0],
                                      [-params.d1_m / iz, params.d2_m / iz]])
        self._linear_part = self.state_matrices(0.0)[0]
        self._k_r_per_mass, self._k_m_per_inertia = params.k_r / m, params.k_m / iz
        self._unit_matched_friction = self.matched_friction(1.0)
        travel_disturbance = np.zeros((4, 6))
        travel_disturbance[1, 1], travel_disturbance[1, 4] = 1.0 / m, -1.0
        travel_and_yaw = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
        joints = np.zeros((8, 2))
        joints[[Y, YAW], [0, 1]] = 1.0
        joints[[SCALE_1, SCALE_2], 0] = 1.0
        joints[[SCALE_1, SCALE_2], 1] = -params.d1_m, params.d2_m
        measured = joints @ travel_and_yaw
        self.linear_plant = LinearPlant(
            state=self._linear_part,
            force=self.input_matrix,
            disturbance=travel_disturbance,
            friction=np.array([[0.0, 0.0], [1.0 / m, 0.0], [0.0, 0.0], [0.0, 1.0 / iz]]),
            sliding_velocity=np.array([[0.0, 1.0, 0.0, 0.0]]),
            friction_load=np.array([[0.0, 0.0, 1.0, 0.0]]),
            friction_load_offset=np.zeros(1),
            friction_contact=np.zeros(2, dtype=int),
            friction_base=np.array([params.weight_n * params.mu_s, 0.0]),
            friction_load_gain=np.array([[-params.k_r], [-params.k_m]]),
            stick_input=np.zeros(1, dtype=int),
            breakaway_factor=1.0,
            output=np.vstack([measured, np.roll(measured, 1, axis=1)]),  # v, w follow y, xi
        )

    def state_matrices(self, sign_v_xi: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """A (4, 4) and B (4, 2) of paper eq. 10 for a given ``sgn(v xi)`` (-1, 0 or +1).

        ``sign_v_xi = 0`` is the friction-free linear part (the bearings' yaw stiffness only).
        """
        p = self.params
        m, iz = p.mass_kg, p.yaw_inertia_kg_m2
        a = np.array([[0.0, 1.0, 0.0, 0.0],
                      [0.0, -p.air_damping_n_s_m / m, p.k_r * sign_v_xi / m, 0.0],
                      [0.0, 0.0, 0.0, 1.0],
                      [0.0, 0.0, (p.k_e + p.k_m * sign_v_xi) / iz, 0.0]])
        return a, self.input_matrix.copy()

    def matched_friction(self, v: float) -> np.ndarray:
        """Coulomb friction as motor-force equivalents d (2,), so that the model is B (u - d).

        ``d = W mu_s sgn(v) [d2, d1] / (d1 + d2)``: it loads the travel by ``W mu_s sgn(v)`` and
        the yaw by ``(-d1 d2 + d2 d1) / (d1 + d2) = 0``.
        """
        p = self.params
        split = np.array([p.d2_m, p.d1_m]) / (p.d1_m + p.d2_m)
        return p.weight_n * p.mu_s * float(np.sign(v)) * split

    def derivative(self, x: np.ndarray, u: np.ndarray, friction: str = "coulomb",
                   disturbance: np.ndarray | None = None,
                   velocity_scale_m_s: float = SMOOTH_FRICTION_VELOCITY_M_S) -> np.ndarray:
        """x' of the nonlinear model for applied motor forces u (2,), disturbances d (6,).

        d is ``[F_tool (3), a_base (3)]`` as in the high-fidelity model; only its travel
        component ``F_tool_y - m a_base_y`` acts here.

        ``coulomb`` uses sgn(v) (0 at v = 0: sticking is the sampled model's business, see
        ``integrator.PiecewiseExactIntegrator``); ``smooth`` replaces every sgn(v) by
        ``tanh(v / v_s)``, which makes the right-hand side Lipschitz so that integrators can be
        compared on it.
        """
        if friction not in FRICTION_LAWS:
            raise ValueError(f"friction: {friction!r} is not one of {', '.join(FRICTION_LAWS)}")
        y, v, xi, w = x
        direction = np.sign(v) if friction == "coulomb" else np.tanh(v / velocity_scale_m_s)
        xdot = self._linear_part @ x + self.input_matrix @ (
            np.asarray(u, dtype=float) - self._unit_matched_friction * direction)
        xdot[1] += self._k_r_per_mass * abs(xi) * direction
        xdot[3] += self._k_m_per_inertia * abs(xi) * direction
        if disturbance is not None:
            xdot += self.linear_plant.disturbance @ disturbance
        return xdot

    @property
    def n_states(self) -> int:
        return 4

    def position_index(self, joint: str) -> int:
        """Index of a joint's position in the state ([y, v, xi, w]: only y and yaw)."""
        return 2 * self.JOINT_COORDINATE[joint]

    def velocity_index(self, joint: str) -> int:
        return 2 * self.JOINT_COORDINATE[joint] + 1
