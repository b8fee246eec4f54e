"""SMC synthesis on the identified model (paper section 4): poles, K and phi to H and checks.

The sliding surface ``H = [[-p1, 1, 0, 0], [0, 0, -p2, 1]]`` places the sliding poles p1, p2
(``servo_controller.laws.smc``); the design checks are ``design_smc``'s: the sliding and
reaching eigenvalues of ``A - B (HB)^-1 HA``, the reaching margin against the identified
friction, the boundary layer's poles ``-K/phi``, the loop linearised inside it, and the yaw
stiffness left once ``H A x`` has cancelled the bearings' (with the k_e error that zeroes it:
notes 3(b), the number to hold against the identification's uncertainty of k_e).
"""
from dataclasses import dataclass

from platform_sim.model.parameters import PlatformParameters
from servo_controller.laws.smc import SmcDesign, SmcParameters, design_smc


@dataclass(frozen=True)
class SmcSynthesis:
    parameters: SmcParameters
    design: SmcDesign
    evaluation: SmcDesign | None  # the same law checked on another plant, if asked

    def report(self) -> str:
        text = self.design.report()
        if self.evaluation is not None:
            text += "\n\nChecked on the evaluation plant:\n" + self.evaluation.report()
        return text


def synthesise_smc(design_model: PlatformParameters, poles: tuple[float, float],
                   gains: tuple[float, float], boundary_layer: tuple[float, float],
                   switching: str = "saturation", feedback_source: str = "true_state",
                   evaluation_plant: PlatformParameters | None = None) -> SmcSynthesis:
    """The SMC on ``design_model`` (the identified model), with its design checks.

    ``evaluation_plant``: another plant to check the same law on (e.g. the true parameters,
    or the model with k_e at the edge of its uncertainty). ValueError if HB is singular.
    """
    params = SmcParameters(sliding_pole_travel=poles[0], sliding_pole_yaw=poles[1],
                           k1=gains[0], k2=gains[1], phi1=boundary_layer[0],
                           phi2=boundary_layer[1], switching=switching,
                           feedback_source=feedback_source, design_model=design_model)
    evaluation = (design_smc(evaluation_plant, params) if evaluation_plant is not None
                  else None)
    return SmcSynthesis(params, design_smc(design_model, params), evaluation)
