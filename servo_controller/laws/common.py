"""What every control law shares: input checks, the finite-output guarantee, design gating."""
from math import isfinite

import numpy as np

from servo_controller.reference import ReferenceSample


def check_reference(reference: ReferenceSample) -> None:
    """ValueError unless ``reference`` is a ReferenceSample with finite entries.

    ReferenceSample checks itself when built; its arrays are still mutable, so check again.
    """
    if not isinstance(reference, ReferenceSample):
        raise ValueError(f"reference: need a ReferenceSample, got {type(reference).__name__}")
    for name in ("position", "velocity", "acceleration"):
        if not np.all(np.isfinite(getattr(reference, name))):
            raise ValueError(f"reference.{name}: must be finite")


def reference_values(reference: ReferenceSample) -> tuple[list, list, list]:
    """``check_reference``, then the position, velocity and acceleration as lists of floats.

    The per-period path of the laws: one ``isfinite`` of the sum (finite unless an entry is not,
    or the sum overflows; only then the full check, which raises naming the array).
    """
    if not isinstance(reference, ReferenceSample):
        raise ValueError(f"reference: need a ReferenceSample, got {type(reference).__name__}")
    position = reference.position.tolist()
    velocity = reference.velocity.tolist()
    acceleration = reference.acceleration.tolist()
    if not isfinite(sum(position) + sum(velocity) + sum(acceleration)):
        check_reference(reference)
    return position, velocity, acceleration


def check_finite_forces(forces: np.ndarray) -> np.ndarray:
    """``forces`` (2,) if finite; a law never returns NaN or inf, it raises ValueError."""
    if not np.all(np.isfinite(forces)):
        raise ValueError(f"control law produced a non-finite force {forces}")
    return forces


def check_finite_pair(force_1: float, force_2: float) -> None:
    """``check_finite_forces`` for two Python floats."""
    if not (isfinite(force_1) and isfinite(force_2)):
        raise ValueError(f"control law produced a non-finite force {np.array([force_1, force_2])}")


def clip(value: float, low: float, high: float) -> float:
    """``np.clip`` of one float, to the bit: NaN passes, a tie keeps ``value`` (signed zeros)."""
    value = low if value < low else value
    return high if value > high else value


def design_warning(is_stable: bool, allow_unstable: bool, problem: str) -> str | None:
    """None for a stable design; ``problem`` if an unstable one is allowed; else ValueError."""
    if is_stable:
        return None
    if not allow_unstable:
        raise ValueError(f"{problem} (set allow_unstable_design to run it anyway)")
    return problem
