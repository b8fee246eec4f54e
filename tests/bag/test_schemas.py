"""Schema texts and type hashes against rosbag2's rules, rosbags and the installed files."""
import sys
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from experiment_runner.bag.schemas import message_definition, type_description_hash

SHARE = Path(sys.prefix, "share")
DELIMITER = "=" * 80
JAZZY = get_typestore(Stores.ROS2_JAZZY)
RUN_TYPES = [
    "sensor_msgs/msg/JointState",
    "rosgraph_msgs/msg/Clock",
    "std_msgs/msg/String",
    "trajectory_msgs/msg/JointTrajectory",
    "diagnostic_msgs/msg/DiagnosticArray",
    "trajectory_msgs/msg/MultiDOFJointTrajectory",
]


def msg_file(name: str) -> str:
    package, _, type_ = name.replace("/msg/", "/").partition("/")
    return (SHARE / package / "msg" / f"{type_}.msg").read_text()


def built_by_hand(root: str, dependencies: list[str]) -> str:
    """rosbag2's layout, written out: verbatim files, each dependency after a newline,
    80 '=' and `MSG: pkg/Type` (the order is the one rosbag2's depth-first walk over
    sorted dependencies gives, worked out by hand for each type below)."""
    return msg_file(root) + "".join(
        f"\n{DELIMITER}\nMSG: {name}\n{msg_file(name)}" for name in dependencies)


@pytest.mark.parametrize("root, dependencies", [
    ("sensor_msgs/msg/JointState", ["std_msgs/Header", "builtin_interfaces/Time"]),
    ("rosgraph_msgs/msg/Clock", ["builtin_interfaces/Time"]),
    ("std_msgs/msg/String", []),
    ("trajectory_msgs/msg/JointTrajectory", [
        "std_msgs/Header", "builtin_interfaces/Time",
        "trajectory_msgs/JointTrajectoryPoint", "builtin_interfaces/Duration"]),
    # Sorted: diagnostic_msgs/... before std_msgs/...; KeyValue right after DiagnosticStatus.
    ("diagnostic_msgs/msg/DiagnosticArray", [
        "diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue",
        "std_msgs/Header", "builtin_interfaces/Time"]),
])
def test_schema_text_is_rosbag2s(root, dependencies):
    assert message_definition(root) == built_by_hand(root, dependencies)


def test_each_dependency_appears_once():
    # Vector3 is reached through both Transform and Twist; Time through Header only.
    text = message_definition("trajectory_msgs/msg/MultiDOFJointTrajectory")
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(headers) == len(set(headers))
    assert "MSG: geometry_msgs/Vector3" in headers
    assert text.count(DELIMITER) == len(headers)


@pytest.mark.parametrize("type_name", RUN_TYPES)
def test_schema_has_the_types_rosbags_knows_for_jazzy(type_name):
    parsed = get_types_from_msg(message_definition(type_name), type_name)
    for name, fields in parsed.items():
        assert fields == JAZZY.fielddefs[name], name
    # rosbags' own generator (it drops comments) names the same set of dependencies.
    generated = JAZZY.generate_msgdef(type_name, ros_version=2)[0]
    ours = message_definition(type_name)
    assert ({line for line in generated.splitlines() if line.startswith("MSG: ")}
            == {line for line in ours.splitlines() if line.startswith("MSG: ")})


@pytest.mark.parametrize("type_name", RUN_TYPES)
def test_type_hash_is_the_rihs01_rosbags_computes(type_name):
    assert type_description_hash(type_name) == JAZZY.hash_rihs01(type_name)
    assert type_description_hash(type_name).startswith("RIHS01_")


def test_missing_type_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="NoSuchType.msg"):
        message_definition("std_msgs/msg/NoSuchType")
