# The integrator's per-period arithmetic, typed for Cython (integrator.py is its source).

cpdef void apply_map(const double[:, ::1] matrix, const double[::1] w, double[::1] out) except *

cpdef bint common_cells(const double[:, ::1] matrix, const double[::1] w, Py_ssize_t n,
                        const unsigned char[::1] relevant, const unsigned char[::1] signs,
                        Py_ssize_t series_width, double[::1] z) except? False


cdef class CommonPeriod:
    cdef const double[:, :, ::1] maps
    cdef const unsigned char[::1] new_command, relevant, signs
    cdef double[::1] work, observed, trial, z
    cdef Py_ssize_t first, n, series_width
    cdef bint checked

    cpdef bint advance(self, double before_1, double before_2, double after_1,
                       double after_2) except? False
