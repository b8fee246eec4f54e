# The force-command filters' per-sample arithmetic, typed for Cython (filters.py is its source).

cpdef void filter_step(const double[::1] b, const double[::1] a, double[:, ::1] state,
                       double[::1] last_output, const double[::1] x, double[::1] y) except *


cdef class DiscreteFilter:
    cdef public Py_ssize_t channels
    cdef public object b, a, state, last_output
    cdef public double[::1] _b, _a, _last_output  # the typed views of b, a, last_output
    cdef public double[:, ::1] _state  # and of state

    cpdef void step_into(self, const double[::1] x, double[::1] y) except *
