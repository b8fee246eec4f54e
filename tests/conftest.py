"""Tests start real executables and look them up as ``ros2 run`` does: the ament index must
find this install whatever the caller's environment (CI sets no AMENT_PREFIX_PATH)."""
import os

from experiment_runner.processes import with_own_prefix

with_own_prefix(os.environ)
