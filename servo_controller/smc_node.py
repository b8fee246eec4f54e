"""``ros2 run servo_controller smc``: the sliding mode controller (paper eqs. 11-12) as a node.

The design (H from the requested sliding poles, the reaching margin against friction, the net
yaw stiffness) is checked and logged at start; an unstable design is refused unless
``allow_unstable_design`` is set.
"""
from platform_sim.node_main import spin_node
from servo_controller.controller_node import make_controller_node


def main(args: list[str] | None = None) -> int:
    return spin_node(make_controller_node("smc"), "smc_controller", args)


if __name__ == "__main__":
    raise SystemExit(main())
