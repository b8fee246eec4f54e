"""The small sweep the sweep tests share: fast points, one axis value that fails."""
from experiment_runner import sweep as sweeps

EXPERIMENT = {"name": "tiny", "controller": "pdf",
              "plant": {"fidelity": "analytical"},
              "controller_parameters": {"pk1v": 1600.0, "pk2v": -149.56},
              "trajectory": {"profile": "step", "amplitude_m": 0.005, "start_s": 0.02,
                             "settle_s": 0.3}}
DELAY = "plant.drive.computation_delay_s"


def tiny_sweep(**changes) -> sweeps.Sweep:
    """Six grid points (one beyond the machine's delay limit: it fails) times two samples."""
    return sweeps.Sweep.from_dict({
        "experiment": EXPERIMENT,
        "grid": {"controller_parameters.pk1v": [800.0, 1600.0, 3200.0],
                 DELAY: [0.0, 0.0025]},
        "random": {"samples": 2, "seed": 7,
                   "uniform": {"plant.platform.payload_mass_kg": [0.0, 5.0]}},
        **changes})
