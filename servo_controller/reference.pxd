# The reference's sample, typed for Cython (reference.py is its source).

cpdef void sample_reference(const long long[::1] times_ns, const double[:, ::1] table,
                            long long time_ns, double[::1] out) except *
