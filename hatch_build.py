"""Build hook: compile the per-period modules with Cython, for the wheel and the editable
install alike.

Each module in ``COMPILED`` is plain Python, typed for Cython by the ``.pxd`` beside it and by
its ``@cython.locals``; Cython turns it into C (in ``build/cython``), and the system's C
compiler (``CC``, else Python's own, else ``cc``) builds the extension module beside the
``.py``, which Python then imports instead of it. ``-ffp-contract=off`` and no fast-math keep
every floating-point operation the one IEEE operation the source writes, as the interpreter
does, so the compiled and the interpreted modules agree to the bit.
"""
import os
import shlex
import subprocess
import sysconfig
from concurrent.futures import ThreadPoolExecutor

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

COMPILED = (
    "platform_sim/model/integrator.py",
    "platform_sim/machine.py",
    "platform_sim/drive_state.py",
    "servo_controller/reference.py",
    "servo_controller/feedback.py",
    "servo_controller/laws/common.py",
    "servo_controller/laws/filters.py",
    "servo_controller/laws/pdf.py",
    "servo_controller/laws/smc.py",
    "servo_controller/laws/alarms.py",
    "experiment_runner/inprocess.py",
)
"""The modules of one control period (the plant's, the drives', the laws' and the in-process
loop's), in dependency order."""

DIRECTIVES = {"language_level": 3, "embedsignature": True}
"""Cython's defaults otherwise: bounds and negative indices checked, a division by zero is a
ZeroDivisionError, as in the interpreter."""

FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-w"]


class CythonBuildHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict) -> None:
        from Cython.Build import cythonize

        os.chdir(self.root)
        build_dir = os.path.join("build", "cython")
        self.app.display_info(f"cythonizing {len(COMPILED)} modules")
        cythonize(list(COMPILED), build_dir=build_dir, compiler_directives=DIRECTIVES,
                  quiet=True)
        suffix = sysconfig.get_config_var("EXT_SUFFIX")
        compiler = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
        include = f"-I{sysconfig.get_paths()['include']}"

        def build(source: str) -> str:
            target = source.removesuffix(".py") + suffix
            c_file = os.path.join(build_dir, source.removesuffix(".py") + ".c")
            command = [*compiler, *FLAGS, include, c_file, "-o", target, "-lm"]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"compiling {source} failed ({shlex.join(command)}):\n"
                                   f"{done.stderr}")
            return target

        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            targets = list(pool.map(build, COMPILED))
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        build_data["artifacts"].extend(targets)
