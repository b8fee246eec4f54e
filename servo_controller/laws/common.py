"""What every control law shares: input checks, the finite-output guarantee, design gating,
and ``LawPeriod``, the typed per-period form of a law that the laws' nodes and the in-process
loop both step (typed by ``common.pxd``, compiled)."""
from math import isfinite

import numpy as np
from cython.cimports.libc.math import isfinite as c_isfinite

from servo_controller.feedback import checked_arrays
from servo_controller.reference import ReferenceSample

FORCES, NON_FINITE_FORCE = 0, 1
"""What a law's period reports: its forces, or forces that are not finite (the law raises)."""


def clip(value, low, high):
    """``np.clip`` of one float: NaN passes, a tie keeps ``value``."""
    value = low if value < low else value
    return high if value > high else value


def finite_pair(forces):
    """Whether both forces (2,) are finite."""
    return c_isfinite(forces[0]) and c_isfinite(forces[1])


def typed_reduce(instance) -> tuple:
    """``__reduce__`` of a typed class (compiled, it has no ``__dict__``): its attributes by
    name, a typed array as the array it views, so that a copy shares what the original shares
    (a law's feedback memory with its estimator)."""
    names = [name for klass in type(instance).__mro__ for name, value in vars(klass).items()
             if type(value).__name__ == "getset_descriptor" and not name.startswith("__")]
    values = {}
    for name in names or vars(instance):  # uncompiled: a plain object's attributes
        value = getattr(instance, name)
        values[name] = value.base if type(value).__name__ == "_memoryviewslice" else value
    return _rebuilt, (type(instance), values)


def _rebuilt(kind: type, values: dict):
    instance = kind.__new__(kind)
    for name, value in values.items():
        try:
            setattr(instance, name, value)
        except AttributeError:  # a property: derived from the attributes, not set
            pass
    return instance


class LawPeriod:
    """A law's state between periods and its constants, with ``step``, one period of the law.

    Subclassed by each law (``PdfLaw``, ``SmcLaw``); the law's Python class (``PdfServo``,
    ``SlidingModeController``) holds one, steps it in ``compute`` and sets it from its
    parameters.
    """

    def __reduce__(self):
        return typed_reduce(self)

    def step(self, position, velocity, reference, injected, out):
        """``out``: the motor forces (2,) for this period from the measurement's position and
        velocity, the reference ``[r_y, r_xi, v_y, v_xi, a_y, a_xi]`` and the injected
        excitation (2,); FORCES, or NON_FINITE_FORCE."""
        raise NotImplementedError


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
