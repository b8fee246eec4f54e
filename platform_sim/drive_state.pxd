# The drives' saturation count, typed for Cython (drive_state.py is its source).

cpdef bint saturation_due(double f1, double f2, double at_limit_n, long long[::1] saturated,
                          double period_s, double alarm_s, bint latched) except? False
