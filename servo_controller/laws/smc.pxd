# The SMC's period, typed for Cython (smc.py is its source).

from servo_controller.laws.common cimport LawPeriod

cpdef double sign(double value)
cpdef double row_times(const double[::1] row, double a, double b, double c, double d)


cdef class SmcLaw(LawPeriod):
    cdef public double sliding_1, sliding_2  # the last S
    cdef public double phi_1, phi_2, k_1, k_2, limit, d1, d2, period
    cdef public bint saturation, from_scales
    cdef public double[:, ::1] h, hb_inverse
    cdef public double[:, :, ::1] ha
    cdef public double[::1] previous, feedback
