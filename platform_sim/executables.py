"""The console scripts of the three packages: each installs the stop-signal handling
(platform_sim.stopping) before it imports its module, then runs the module's function.

Importing a node's module (rclpy, numpy, scipy, the models) takes 0.7-2.7 s on a 2-core host.
A SIGINT in that time used to be lost by a process that inherited SIGINT ignored (a script's
background job): it then ran until a second signal. With SIGINT at its default it printed a
KeyboardInterrupt traceback. Now such a signal stops the process quietly with exit code 0, as
a stop does once it runs. What is left is the interpreter's own start (twice: the ROS wheels
re-exec it to set the library path), before any code of ours can run.
"""
import importlib
from collections.abc import Callable

from platform_sim.dds import use_discovery_profile
from platform_sim.stopping import stop_on_signals


def _executable(target: str) -> Callable[[], int]:
    module_name, function_name = target.split(":")

    def main() -> int:
        stop_on_signals()
        use_discovery_profile()  # before rclpy creates a participant (platform_sim/dds.py)
        try:
            run = getattr(importlib.import_module(module_name), function_name)
        except KeyboardInterrupt:  # stopped while starting: nothing was open yet
            return 0
        return run()
    main.__doc__ = f"``{target}``, with the stop signals handled from the start."
    return main


plant = _executable("platform_sim.plant_node:main")
smc = _executable("servo_controller.smc_node:main")
pdf = _executable("servo_controller.pdf_node:main")
runner = _executable("experiment_runner.runner_node:main")
reference = _executable("experiment_runner.reference_node:main")
paper_experiments = _executable("experiment_runner.main:main")
analyse_bag = _executable("experiment_runner.analyse_cli:analyse_main")
build_report = _executable("experiment_runner.analyse_cli:build_report_main")
bag_player = _executable("experiment_runner.player_node:main")
foxglove_bridge = _executable("experiment_runner.foxglove_bridge:main")
repair_bag = _executable("experiment_runner.bag.repair:main")
identify_plant = _executable("experiment_runner.design.cli:identify_main")
design_smc = _executable("experiment_runner.design.cli:design_smc_main")
reduce_to_pdf = _executable("experiment_runner.design.cli:reduce_main")
servo_design_chain = _executable("experiment_runner.design.cli:chain_main")
frequency_response = _executable("experiment_runner.design.cli:frequency_response_main")
sweep = _executable("experiment_runner.sweep:main")
robustness_study = _executable("experiment_runner.analysis.robustness:main")
