"""Pure numpy/scipy plant models of the platform (no rclpy): parameters, the paper's analytical
model, the high-fidelity 6-DOF model and the disturbances that drive it."""
