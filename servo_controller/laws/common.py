"""What every control law shares: input checks, the finite-output guarantee, design gating."""
from math import isfinite

import numpy as np

from platform_sim._kernels import STATUS
from servo_controller.feedback import checked_arrays
from servo_controller.reference import ReferenceSample

FORCES, NON_FINITE_FORCE = STATUS["forces"], STATUS["non_finite_force"]
"""What a law's kernel reports: its forces, or forces that are not finite (the law raises)."""


def check_reference(reference: ReferenceSample) -> None:
    """ValueError unless ``reference`` is a ReferenceSample with finite entries.

    ReferenceSample checks itself when built; its arrays are still mutable, so check again.
    """
    if not isinstance(reference, ReferenceSample):
        raise ValueError(f"reference: need a ReferenceSample, got {type(reference).__name__}")
    for name in ("position", "velocity", "acceleration"):
        if not np.all(np.isfinite(getattr(reference, name))):
            raise ValueError(f"reference.{name}: must be finite")


def reference_array(reference: ReferenceSample) -> np.ndarray:
    """``check_reference``, then ``[r_y, r_xi, v_y, v_xi, a_y, a_xi]``, a law kernel's input.

    The per-period path of the laws: one ``isfinite`` of the sum (finite unless an entry is not,
    or the sum overflows; only then the full check, which raises naming the array).
    """
    if not isinstance(reference, ReferenceSample):
        raise ValueError(f"reference: need a ReferenceSample, got {type(reference).__name__}")
    values = np.concatenate((reference.position, reference.velocity, reference.acceleration))
    if values.shape != (6,):
        raise ValueError(f"reference: need three arrays of shape (2,), got {values.size} values")
    if not isfinite(sum(values.tolist())):
        check_reference(reference)
    return values.astype(float, copy=False)


def layout_vector(layout: dict[str, int], values: dict) -> np.ndarray:
    """A kernel's constants vector: each value (a number or an array, flattened row-major)
    from its offset in ``layout`` (a dict the kernels export, with its ``size``)."""
    vector = np.zeros(layout["size"])
    for name, value in values.items():
        value = np.asarray(value, dtype=float).ravel()
        vector[layout[name]:layout[name] + value.size] = value
    return vector


def kernel_inputs(measurement, reference: ReferenceSample,
                  excitation) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A law kernel's inputs for one period: the measurement's position and velocity, the
    reference's six values and the injected excitation (``excitation.per_motor``, zeros if
    None); ValueError on a malformed or non-finite measurement or reference."""
    values = reference_array(reference)
    position, velocity = checked_arrays(measurement)
    injected = (np.zeros(2) if excitation is None else
                np.ascontiguousarray(excitation.per_motor(measurement.time_ns), dtype=float))
    return position, velocity, values, injected


def kernel_forces(status: int, out: np.ndarray) -> np.ndarray:
    """``out``, the forces a law kernel wrote, if it reported them; else ValueError."""
    if status != FORCES:
        raise ValueError(f"control law produced a non-finite force {out}")
    return out


def design_warning(is_stable: bool, allow_unstable: bool, problem: str) -> str | None:
    """None for a stable design; ``problem`` if an unstable one is allowed; else ValueError."""
    if is_stable:
        return None
    if not allow_unstable:
        raise ValueError(f"{problem} (set allow_unstable_design to run it anyway)")
    return problem
