"""The whole graph, for users with a full ROS 2 install: plant, controller and the reference.

``ros2 launch experiment_runner graph.launch.py`` performs the runner's default move (two 30 mm
cycles) with the PDF on the high-fidelity plant, then holds; Ctrl-C stops it. Record it with
any recorder (``ros2 bag record -s mcap /clock /platform/state /servo/command
/experiment/trajectory``) and ``analyse-bag`` reads the bag.

Arguments: controller:=pdf|smc, fidelity:=high_fidelity|analytical, plant_params:=<file>,
controller_params:=<file> (``ros__parameters`` YAML files, e.g. a ``ros2 param dump``),
reference:=true|false (false: publish /experiment/trajectory yourself), reference_args:=
'<options of ros2 run experiment_runner reference>' (e.g. '--profile step --amplitude 0.001'),
observers:=N (the plant's ``loop.observers``: step 0 waits for N readers of /platform/state
beyond the controller; a launch_testing probe sees the whole move). ``--show-args`` describes
each.

A thin list of executables and their arguments, nothing more: tests/graph/test_launch.py starts
exactly what this file lists (``launch`` is not installable there).
"""
import shlex

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node


def _nodes(context):
    def arg(name: str) -> str:
        return context.launch_configurations[name]

    if not arg("observers").isdigit():
        raise ValueError(f"observers:={arg('observers')}: a number of readers (0, 1, 2, ...)")
    plant_params = [{"fidelity": arg("fidelity"), "loop.observers": int(arg("observers"))}] + (
        [arg("plant_params")] if arg("plant_params") else [])
    controller_params = [arg("controller_params")] if arg("controller_params") else []
    nodes = [
        Node(package="platform_sim", executable="plant", name="platform_sim",
             output="screen", parameters=plant_params),
        Node(package="servo_controller", executable=arg("controller"),
             name=f"{arg('controller')}_controller", output="screen",
             parameters=controller_params),
    ]
    if arg("reference") == "true":
        nodes.append(Node(package="experiment_runner", executable="reference", name="reference",
                          output="screen", arguments=shlex.split(arg("reference_args"))))
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="pdf", choices=["pdf", "smc"],
                              description="the controller node: the FANUC-style PDF or the "
                                          "sliding mode controller"),
        DeclareLaunchArgument("fidelity", default_value="high_fidelity",
                              choices=["high_fidelity", "analytical"],
                              description="the plant model: the 6-DOF solid model or the "
                                          "paper's analytical 4-state model"),
        DeclareLaunchArgument("plant_params", default_value="",
                              description="a ros__parameters YAML file for the plant "
                                          "(platform_sim), e.g. a ros2 param dump; empty: "
                                          "the defaults"),
        DeclareLaunchArgument("controller_params", default_value="",
                              description="a ros__parameters YAML file for the controller "
                                          "(pdf_controller or smc_controller), e.g. a ros2 "
                                          "param dump; empty: the defaults"),
        DeclareLaunchArgument("reference", default_value="true", choices=["true", "false"],
                              description="start the reference node; false: publish "
                                          "/experiment/trajectory (transient local) yourself"),
        DeclareLaunchArgument("reference_args", default_value="",
                              description="options of ros2 run experiment_runner reference, "
                                          "e.g. '--profile step --amplitude 0.001'; empty: "
                                          "the runner's default move (two 30 mm cycles)"),
        DeclareLaunchArgument("observers", default_value="0",
                              description="hold the plant at step 0 until this many readers "
                                          "of /platform/state beyond the controller have "
                                          "matched (a test's probe, a recorder), so that they "
                                          "see the whole move; 0: start at once"),
        OpaqueFunction(function=_nodes),
    ])
