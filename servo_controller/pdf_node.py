"""``ros2 run servo_controller pdf``: the FANUC-style PDF (I-P) servo, one loop per motor."""
from platform_sim.node_main import spin_node
from servo_controller.controller_node import make_controller_node


def main(args: list[str] | None = None) -> int:
    return spin_node(make_controller_node("pdf"), "pdf_controller", args)


if __name__ == "__main__":
    raise SystemExit(main())
