"""Graph tests start real executables: make sure ``ros2 run``'s lookup can find them."""
import os
import sys

os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
    [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                    if p and p != sys.prefix])
