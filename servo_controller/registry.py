"""The built-in controllers by name: their parameters, their law, their executable (no rclpy).

The nodes, the runner and the in-process runner all build a controller from here, so a graph
run and an in-process run of the same configuration use the same law with the same parameters.
"""
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from servo_controller.laws.pdf import PdfParameters, PdfServo
from servo_controller.laws.smc import SlidingModeController, SmcParameters

# Parameters of every controller node around its law (servo_controller.controller_node), which
# an experiment may set beside the law's own.
NODE_PARAMETERS = {"following_error_limit_m": 0.02, "stale_state_timeout_s": 2.0}


@dataclass(frozen=True)
class ControllerSpec:
    params_cls: type
    build: Callable[[Any, float], Any]  # (parameters, control period in s) -> law
    package: str
    executable: str
    node_name: str


CONTROLLERS: dict[str, ControllerSpec] = {
    "smc": ControllerSpec(SmcParameters, SlidingModeController, "servo_controller", "smc",
                          "smc_controller"),
    "pdf": ControllerSpec(PdfParameters,
                          lambda params, period_s: PdfServo(params, params.design_model,
                                                            period_s),
                          "servo_controller", "pdf", "pdf_controller"),
}
