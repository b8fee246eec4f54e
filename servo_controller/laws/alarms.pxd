# The servo alarms' check, typed for Cython (alarms.py is its source).

cpdef bint alarm_due(double limit_m, double reference_y, double measured_y, bint law_alarm)
