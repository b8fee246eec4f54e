"""Closed-loop harness for the control-law tests: a law on the emulated analytical machine."""
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from platform_sim import contract
from platform_sim.machine import EmulatedMachine
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from servo_controller.reference import ReferenceSample


def ideal_drive(force_limit_n: float = 300.0) -> DriveParameters:
    """A drive that applies the command: a 1 MHz current loop, no delay, a 1 nm scale."""
    return DriveParameters(force_limit_n=force_limit_n, current_loop_bandwidth_hz=1e6,
                           scale_resolution_m=1e-9)


def frictionless(platform: PlatformParameters | None = None) -> PlatformParameters:
    from dataclasses import replace
    return replace(platform or PlatformParameters(), mu_s=0.0)


@dataclass
class Run:
    """What a closed-loop run recorded, one row per control period (t = k T, k = 0..n)."""

    time_s: np.ndarray
    position: np.ndarray  # (n+1, 8), contract.STATE_JOINTS
    velocity: np.ndarray  # (n+1, 8)
    force: np.ndarray  # (n, 2), the law's output of period k
    reference: np.ndarray  # (n+1, 2) reference positions
    recorded: np.ndarray | None = None  # (n+1, ...) record(law) after each compute

    @property
    def travel_error(self) -> np.ndarray:
        return self.position[:, contract.Y] - self.reference[:, 0]

    @property
    def yaw_error(self) -> np.ndarray:
        return self.position[:, contract.YAW] - self.reference[:, 1]

    @property
    def scale_difference(self) -> np.ndarray:
        return self.position[:, contract.SCALE_1] - self.position[:, contract.SCALE_2]


def run_closed_loop(law, platform: PlatformParameters, period_s: float, duration_s: float,
                    reference: Callable[[float], ReferenceSample],
                    drive: DriveParameters | None = None,
                    initial_position: dict | None = None, initial_velocity: dict | None = None,
                    force_disturbance_n: Callable[[float], np.ndarray] | None = None,
                    record: Callable | None = None, fidelity: str = "analytical") -> Run:
    """Run ``law`` on the emulated machine; ``force_disturbance_n(t)`` adds to the command,
    ``record(law)`` is stored after each compute."""
    machine = EmulatedMachine(fidelity, platform, drive or ideal_drive(), period_s)
    measurement = machine.reset(initial_position, initial_velocity)
    law.reset()
    steps = round(duration_s / period_s)
    positions, velocities, forces, references, recorded = [], [], [], [], []
    for k in range(steps + 1):
        t = k * period_s
        sample = reference(t)
        positions.append(measurement.position)
        velocities.append(measurement.velocity)
        references.append(sample.position)
        force = law.compute(measurement, sample)
        if record is not None:
            recorded.append(record(law))
        if k == steps:
            break
        forces.append(force)
        applied = force if force_disturbance_n is None else force + force_disturbance_n(t)
        measurement = machine.advance(applied)
    return Run(np.arange(steps + 1) * period_s, np.array(positions), np.array(velocities),
               np.array(forces), np.array(references), np.array(recorded) if recorded else None)


def constant_reference(travel_m: float = 0.0, yaw_rad: float = 0.0):
    sample = ReferenceSample.at_rest((travel_m, yaw_rad))
    return lambda t: sample


def measurement(time_ns: int = 0, y: float = 0.0, v: float = 0.0, xi: float = 0.0,
                w: float = 0.0, d1_m: float = 0.046, d2_m: float = 0.054,
                scales: tuple[float, float] | None = None) -> contract.PlatformMeasurement:
    """A measurement of the rigid platform state [y, v, xi, w] (scales from the geometry)."""
    position = np.zeros(8)
    velocity = np.zeros(8)
    position[[contract.Y, contract.YAW]] = y, xi
    velocity[[contract.Y, contract.YAW]] = v, w
    position[[contract.SCALE_1, contract.SCALE_2]] = (
        scales if scales is not None else (y - d1_m * xi, y + d2_m * xi))
    velocity[[contract.SCALE_1, contract.SCALE_2]] = v - d1_m * w, v + d2_m * w
    return contract.PlatformMeasurement(time_ns, position, velocity, np.zeros(2))


def era_poles(response: np.ndarray, order: int, period_s: float) -> np.ndarray:
    """Continuous poles (rad/s) of the modes in a free response, by the eigensystem realisation
    algorithm (Ho-Kalman): SVD of the Hankel matrix of ``response`` (N, outputs).

    A noise-free free response of an n-th order linear discrete system satisfies an exact
    order-n realisation, so the identified z-poles are the loop's own; ``s = ln z / T``.
    """
    response = np.atleast_2d(np.asarray(response, dtype=float).T).T
    rows = min(response.shape[0] // 2, 100)
    hankel = np.hstack([response[i:i + rows] for i in range(rows)])
    shifted = np.hstack([response[i + 1:i + 1 + rows] for i in range(rows)])
    u, sigma, vt = np.linalg.svd(hankel, full_matrices=False)
    u, sigma, vt = u[:, :order], sigma[:order], vt[:order]
    root = np.diag(sigma ** -0.5)
    transition = root @ u.T @ shifted @ vt.T @ root
    return np.log(np.linalg.eigvals(transition).astype(complex)) / period_s


def settling_time(time_s: np.ndarray, response: np.ndarray, final: float,
                  band: float = 0.02) -> float:
    """The first sample time from which |response - final| stays within ``band`` |final|
    (0 if it never leaves the band, inf if it is still outside at the end)."""
    outside = np.nonzero(np.abs(response - final) > band * abs(final))[0]
    if outside.size == 0:
        return 0.0
    return float(time_s[outside[-1] + 1]) if outside[-1] + 1 < time_s.size else np.inf
