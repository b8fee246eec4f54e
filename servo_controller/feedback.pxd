# The feedback's per-period arithmetic, typed for Cython (feedback.py is its source).

cpdef void feedback_values(bint from_scales, double d1, double d2, double period_s,
                           const double[::1] position, const double[::1] velocity,
                           double[::1] previous, double[::1] out) except *
