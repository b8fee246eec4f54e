# The I-P law's period, typed for Cython (pdf.py is its source).

from servo_controller.laws.common cimport LawPeriod
from servo_controller.laws.filters cimport DiscreteFilter


cdef class PdfLaw(LawPeriod):
    # state between periods
    cdef public double z_1, z_2, velocity_command_1, velocity_command_2, move_1, move_2
    cdef public double previous_1, previous_2, ticks, sync_error
    cdef public bint has_previous, sync_alarm
    # constants
    cdef public double ratio, gain_scale, pk1v, pk2v, bound, acceleration_gain_1
    cdef public double acceleration_gain_2, velocity_share, limit, period, kpos, kvff
    cdef public double position_period, sync_gain, sync_limit, r_11, r_12, r_21, r_22, d1, d2
    cdef public bint inject_force, inject_velocity, inject_position, from_scales
    # the force filters, the feedback's memory and work buffers
    cdef public DiscreteFilter torque, notch
    cdef public double[::1] previous, feedback, filtered
