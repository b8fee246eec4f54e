"""Each package.xml declares what its package imports: every import outside the standard library
maps to an exec_depend, and nothing is declared that is not imported."""
import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
PACKAGES = ("platform_sim", "servo_controller", "experiment_runner")
# Python modules -> their rosdep keys (ROS packages are their own keys). A key ending in -pip is
# a PyPI package that rosdep installs with pip: there is no Debian package of it.
ROSDEP_KEYS = {"cython": "cython3", "numpy": "python3-numpy", "scipy": "python3-scipy",
               "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "pytest": "python3-pytest",
               "mcap": "python3-mcap-pip", "mcap_ros2": "python3-mcap-ros2-support-pip",
               "dask": "python3-distributed",  # dask.distributed (it depends on dask)
               "lz4": "python3-lz4", "zstandard": "python3-zstandard",
               "foxglove": "python3-foxglove-sdk-pip", "websockets": "python3-websockets",
               "rosbags": "python3-rosbags-pip"}
ROS_PACKAGES = {"rclpy", "ament_index_python", "builtin_interfaces", "std_msgs", "std_srvs",
                "sensor_msgs", "trajectory_msgs", "diagnostic_msgs", "rosgraph_msgs",
                "rcl_interfaces", "launch", "launch_ros", *PACKAGES}


def imported_modules(package: str) -> set[str]:
    found = set()
    sources = [*(ROOT / package).rglob("*.py"), *(ROOT / "ros" / package).rglob("*.py")]
    for path in sources:  # the package, and its launch files
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {package}


def declared(package: str) -> set[str]:
    manifest = ET.parse(ROOT / "ros" / package / "package.xml").getroot()
    return {e.text for e in manifest.iter("exec_depend")}


@pytest.mark.parametrize("package", PACKAGES)
def test_every_import_is_an_exec_depend_and_every_exec_depend_is_imported(package):
    modules = imported_modules(package)
    unknown = modules - set(ROSDEP_KEYS) - ROS_PACKAGES
    assert not unknown, f"imports with no rosdep key in this test's table: {unknown}"
    needed = {ROSDEP_KEYS.get(m, m) for m in modules}
    assert declared(package) == needed
