"""An experiment without ROS: the same machine and the same law, stepped in one loop.

For sweeps, design studies and tests. It performs exactly the computation of the lockstep graph
(same configuration objects, same float64 values through the messages), so a graph run's bag and
an in-process run of one experiment agree to the last bit; the tests hold both to that.
"""
from collections.abc import Callable

import numpy as np

from experiment_runner.bag.reader import ReferenceTrajectory, RunRecord
from experiment_runner.experiment import Experiment


def run_in_process(experiment: Experiment,
                   progress: Callable[[int, int], None] | None = None) -> RunRecord:
    """Run ``experiment`` for its number of steps; the result has a bag's layout."""
    if experiment.spec is None:
        raise ValueError(f"controller: {experiment.controller!r} runs only in the graph")
    steps = experiment.steps
    machine = experiment.plant.build_machine()
    law = experiment.spec.build(experiment.controller_config(), experiment.period_s)
    reference = experiment.reference()
    m = machine.reset(experiment.plant.initial_position)
    time_ns = np.empty(steps, dtype=np.int64)
    position = np.empty((steps, m.position.size))
    velocity = np.empty_like(position)
    applied = np.empty((steps, 2))
    command = np.empty((steps, 2))
    sample, compute, advance = reference.sample, law.compute, machine.advance
    for k in range(steps):
        time_ns[k], position[k], velocity[k], applied[k] = (m.time_ns, m.position, m.velocity,
                                                            m.applied_force_n)
        command[k] = compute(m, sample(m.time_ns))
        m = advance(command[k])
        if progress is not None and (k + 1) % 1000 == 0:
            progress(k + 1, steps)
    return RunRecord(
        state_time_ns=time_ns, position=position, velocity=velocity, applied_force_n=applied,
        command_time_ns=time_ns.copy(), command_force_n=command, clock_time_ns=time_ns.copy(),
        reference=ReferenceTrajectory(time_ns=reference.time_ns, position=reference.position,
                                      velocity=reference.velocity,
                                      acceleration=reference.acceleration),
        diagnostics=(), configuration={"experiment": experiment.to_dict(),
                                       "source": "in-process"})
