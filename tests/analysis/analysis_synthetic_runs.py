"""Synthetic runs with the RunRecord attribute names, so the analysis is tested without bags.

A plain module with a unique name (not conftest.py), so that importing it from the tests
cannot pick up another folder's helpers.
"""
from types import SimpleNamespace

import numpy as np

PERIOD_NS = 1_000_000  # 1 ms control period
ORIGIN_NS = 1_700_000_000_000_000_000  # a wall-clock-like origin: stamps must be made relative


def second_order_step(t, step_s, amplitude, natural_rad_s, damping):
    """Closed-form unit-step response of an underdamped 2nd-order system, delayed to step_s."""
    tau = np.clip(t - step_s, 0.0, None)
    damped = natural_rad_s * np.sqrt(1 - damping ** 2)
    phase = np.arccos(damping)
    response = 1 - np.exp(-damping * natural_rad_s * tau) * np.sin(damped * tau + phase) / np.sqrt(
        1 - damping ** 2)
    return amplitude * np.where(t >= step_s, response, 0.0)


def make_run(samples=2000, *, step_m=1e-3, damping=0.7, natural_rad_s=20.0, vibration_m=1e-6,
             dither_n=0.0, with_reference=True, seed=0):
    """A step of the travel at 50 ms, a 250 Hz lateral vibration (its peaks fall on samples),
    small rotations, two scales, a command force that follows the acceleration (plus a square
    dither of ``dither_n``)."""
    rng = np.random.default_rng(seed)
    time_ns = ORIGIN_NS + PERIOD_NS * np.arange(samples, dtype=np.int64)
    t = (time_ns - ORIGIN_NS) * 1e-9
    travel = second_order_step(t, 0.05, step_m, natural_rad_s, damping)
    yaw = 2e-6 * np.sin(2 * np.pi * 3 * t) * np.exp(-t)
    position = np.zeros((samples, 8))
    position[:, 0] = travel
    position[:, 1] = yaw
    position[:, 2] = vibration_m * np.sin(2 * np.pi * 250 * t)
    position[:, 3] = 0.3 * vibration_m * np.sin(2 * np.pi * 150 * t + 0.3)
    position[:, 4] = 1e-7 * np.sin(2 * np.pi * 90 * t)
    position[:, 5] = 2e-7 * np.sin(2 * np.pi * 120 * t)
    position[:, 6] = travel - 0.046 * yaw + 1e-8 * rng.standard_normal(samples)
    position[:, 7] = travel + 0.054 * yaw
    velocity = np.gradient(position, t, axis=0)
    force = 7.0 * np.gradient(velocity[:, 0], t)
    dither = dither_n * np.where((np.arange(samples) // 2) % 2 == 0, 1.0, -1.0)
    command = np.column_stack([0.5 * force + dither, 0.5 * force - dither])
    reference = SimpleNamespace(
        time_ns=time_ns,
        position=np.column_stack([np.where(t >= 0.05, step_m, 0.0), np.zeros(samples)]),
        velocity=np.zeros((samples, 2)), acceleration=np.zeros((samples, 2)),
        joints=("platform_y", "platform_yaw"))
    return SimpleNamespace(
        state_time_ns=time_ns, position=position, velocity=velocity,
        applied_force_n=command.copy(), command_time_ns=time_ns, command_force_n=command,
        clock_time_ns=time_ns, reference=reference if with_reference else None,
        diagnostics=(), configuration={})

