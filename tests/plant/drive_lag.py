"""The drives' applied force computed from first principles, to hold the machine to."""
import math
from itertools import pairwise

import numpy as np


def lagged_forces(commands, delay_periods, tau_periods: float) -> np.ndarray:
    """The applied forces at each period's end for the clipped ``commands`` (one per period):
    command j acts from ``j + delay_periods[k]`` (in periods, the delay in force in period k)
    until a later one has started, through ``tau F' = u - F``; zero before the first."""
    applied, out = np.zeros(2), []
    for k, delay in enumerate(delay_periods):
        cuts = sorted({float(k), k + 1.0} | {j + delay for j in range(k + 1)
                                             if k < j + delay < k + 1})
        for start, end in pairwise(cuts):
            j = math.floor(start - delay + 1e-9)  # the last command started by ``start``
            acting = commands[j] if j >= 0 else np.zeros(2)
            applied = acting + (applied - acting) * math.exp(-(end - start) / tau_periods)
        out.append(applied)
    return np.array(out)
