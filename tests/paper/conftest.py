"""These tests start real executables: ``ros2 run``'s lookup must find this install (as in
tests/graph/conftest.py)."""
import os
import sys

os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
    [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                    if p and p != sys.prefix])
