"""Build hook: compile the per-period kernels (platform_sim/kernels.c) into
platform_sim/_kernels, for the wheel and for the editable install alike.

With the system's C compiler (``CC``, else Python's own, else ``cc``) and Python's headers; no
build dependency but hatchling. ``-ffp-contract=off`` and no fast-math keep every floating-point
operation the one IEEE operation the source writes, so the graph and the in-process run, which
both call these kernels, agree to the bit.
"""
import os
import shlex
import subprocess
import sysconfig

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-Wall"]


class KernelsBuildHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict) -> None:
        source = os.path.join("platform_sim", "kernels.c")
        target = os.path.join("platform_sim", "_kernels" + sysconfig.get_config_var("EXT_SUFFIX"))
        compiler = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
        command = [*compiler, *FLAGS, f"-I{sysconfig.get_paths()['include']}",
                   os.path.join(self.root, source), "-o", os.path.join(self.root, target), "-lm"]
        self.app.display_info(f"compiling the kernels: {shlex.join(command)}")
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling {source} failed ({shlex.join(command)}):\n"
                               f"{done.stderr}")
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        build_data["artifacts"].append(target)
