"""What every control law shares: input checks, the finite-output guarantee, design gating."""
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


def check_finite_forces(forces: np.ndarray) -> np.ndarray:
    """``forces`` (2,) if finite; a law never returns NaN or inf, it raises ValueError."""
    if not np.all(np.isfinite(forces)):
        raise ValueError(f"control law produced a non-finite force {forces}")
    return forces


def design_warning(is_stable: bool, allow_unstable: bool, problem: str) -> str | None:
    """None for a stable design; ``problem`` if an unstable one is allowed; else ValueError."""
    if is_stable:
        return None
    if not allow_unstable:
        raise ValueError(f"{problem} (set allow_unstable_design to run it anyway)")
    return problem
