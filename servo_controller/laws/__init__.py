"""Pure control laws (no rclpy): each has reset(), compute(measurement, reference) -> forces (2,),
set_parameters(params) and a ``parameters`` attribute."""
