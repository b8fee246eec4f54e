# The laws' shared per-period pieces, typed for Cython (common.py is their source).

cpdef double clip(double value, double low, double high)
cpdef bint finite_pair(const double[::1] forces)


cdef class LawPeriod:
    cpdef int step(self, const double[::1] position, const double[::1] velocity,
                   const double[::1] reference, const double[::1] injected,
                   double[::1] out) except -1
