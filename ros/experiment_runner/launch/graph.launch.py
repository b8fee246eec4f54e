"""The whole graph, for users with a full ROS 2 install.

``ros2 launch experiment_runner graph.launch.py``.

Arguments: controller:=pdf|smc, fidelity:=high_fidelity|analytical, plant_params:=<file>,
controller_params:=<file> (``ros__parameters`` YAML files, optional). The plant runs unbounded;
the controller answers once a reference arrives on /experiment/trajectory. ``experiment-runner``
runs a whole recorded experiment by itself.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node


def _nodes(context):
    def arg(name: str) -> str:
        return context.launch_configurations[name]

    plant_params = [{"fidelity": arg("fidelity")}] + ([arg("plant_params")]
                                                      if arg("plant_params") else [])
    controller_params = [arg("controller_params")] if arg("controller_params") else []
    return [
        Node(package="platform_sim", executable="plant", name="platform_sim",
             output="screen", parameters=plant_params),
        Node(package="servo_controller", executable=arg("controller"),
             name=f"{arg('controller')}_controller", output="screen",
             parameters=controller_params),
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="pdf", choices=["pdf", "smc"]),
        DeclareLaunchArgument("fidelity", default_value="high_fidelity",
                              choices=["high_fidelity", "analytical"]),
        DeclareLaunchArgument("plant_params", default_value=""),
        DeclareLaunchArgument("controller_params", default_value=""),
        OpaqueFunction(function=_nodes),
    ])
