"""``reference`` / ``ros2 run experiment_runner reference``: the runner's reference, on its own.

Publishes the move the runner would (experiment_runner.trajectories) once, latched, on
/experiment/trajectory, so that a plant and a controller started by ``ros2 run`` or ``ros2
launch`` perform it without the runner. The move is set by options named as the runner's
``trajectory.*`` settings, or by the same names as ROS parameters (which win)::

    reference --profile cyclic --amplitude 0.03 --cycles 2
    reference --profile step --amplitude 0.001 --ros-args -p start_s:=0.1

The reference is a function of simulated time from 0, as the plant's clock starts; the node
keeps the message latched for late joiners until it is stopped. Its parameters are read-only:
a different move is a new run.
"""
import argparse
import dataclasses
import sys

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract
from platform_sim.node_main import spin_node
from platform_sim.parameter_spec import build_dataclass, field_spec
from platform_sim.ros_parameters import ParameterNode, ParameterSet
from servo_controller.trajectory_layout import trajectory_cdr

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
_UNITS = ("_m", "_s")  # --amplitude for amplitude_m, --cycle-period for cycle_period_s


class ReferenceNode(ParameterNode):
    def __init__(self, defaults: TrajectorySpec, period_s: float) -> None:
        super().__init__("reference")
        self.declare_parameter("period_s", period_s, ParameterDescriptor(
            description="control period the reference is sampled at: the plant's [s]",
            read_only=True, floating_point_range=[FloatingPointRange(from_value=1e-5,
                                                                     to_value=0.1)]))
        spec = ParameterSet(self, TrajectorySpec, default=defaults, read_only=True).value
        trajectory = sample(spec, self.get_parameter("period_s").value)
        self._pub = self.create_publisher(JointTrajectory, contract.TRAJECTORY_TOPIC, LATCHED)
        self._pub.publish(trajectory_cdr(trajectory))
        self.get_logger().info(
            f"{spec.profile} reference: {len(trajectory.time_ns)} points over "
            f"{trajectory.duration_ns / 1e9:g} s, published on {contract.TRAJECTORY_TOPIC}")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="reference", description=__doc__.split("\n")[0])
    for f in dataclasses.fields(TrajectorySpec):
        s = field_spec(f)
        flags = [f"--{f.name.replace('_', '-')}"]
        if f.name.endswith(_UNITS):
            flags.insert(0, f"--{f.name.rsplit('_', 1)[0].replace('_', '-')}")
        p.add_argument(*flags, dest=f.name, type=type(f.default), choices=s["choices"],
                       help=f"{s['description']}" + (f" [{s['unit']}]" if s["unit"] else "")
                       + f" (default {f.default})")
    p.add_argument("--period", type=float, default=1e-3, help="control period [s]")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parser().parse_args(argv[:len(argv) - len(ros_args)])
    given = {k: v for k, v in vars(args).items() if v is not None and k != "period"}
    try:
        defaults = build_dataclass(TrajectorySpec, given)
    except ValueError as exc:
        print(f"reference: invalid configuration: {exc}", file=sys.stderr)
        return 2
    return spin_node(lambda: ReferenceNode(defaults, args.period), "reference",
                     ["reference", *ros_args])


if __name__ == "__main__":
    raise SystemExit(main())
