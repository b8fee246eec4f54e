# The machine's per-period arithmetic, typed for Cython (machine.py is its source).

from platform_sim.model.integrator cimport CommonPeriod, apply_map

cpdef double round_half_even(double x)


cdef class Measure:
    cdef public const double[:, ::1] output
    cdef public double travel_limit_m, resolution_m

    cpdef int measure(self, const double[::1] w, Py_ssize_t n, double[::1] out) except -1


cpdef (double, double, double, double, double, double) period_commands(
    double f1, double f2, double limit_n, const double[:, ::1] sent, bint delayed)

cpdef int common_machine_period(double f1, double f2, double limit_n, double[:, ::1] sent,
                                bint delayed, CommonPeriod period, Measure measurement,
                                double[::1] out) except -1
