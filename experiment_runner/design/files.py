"""The design workflow's files: experiment YAML the runner accepts, the report as comments.

Every file a design step writes is an experiment file (``experiment-runner --experiment``
runs it): a name, a controller and its ``controller_parameters`` (with ``design_model.*``,
the identified model), nothing the runner would refuse. What a human wants to read with it
(estimates, design checks, the gain-lowering table) goes above it as ``#`` comments.
"""
from pathlib import Path
from typing import Any

import yaml

from experiment_runner.experiment import Experiment
from platform_sim.model.parameters import PlatformParameters
from platform_sim.parameter_spec import flat_parameters


def nested(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}`` (easier to read and edit)."""
    out: dict[str, Any] = {}
    for dotted, value in flat.items():
        *groups, leaf = dotted.split(".")
        target = out
        for group in groups:
            target = target.setdefault(group, {})
        target[leaf] = value
    return out


def write_experiment_file(path: Path, name: str, controller: str, parameters: Any,
                          comments: str, changed_only: bool = True) -> None:
    """Write a controller's parameters as an experiment file, ``comments`` on top.

    ``changed_only``: only the fields that differ from the parameter class's defaults, except
    the design model, which is always written in full (it is the identification's result).
    """
    flat = flat_parameters(parameters)
    if changed_only:
        defaults = flat_parameters(type(parameters)())
        flat = {k: v for k, v in flat.items()
                if k.startswith("design_model.") or v != defaults.get(k)}
    document = {"name": name, "controller": controller, "controller_parameters": nested(flat)}
    Experiment.from_dict(document)  # refuse to write what the runner would refuse
    header = "".join(f"# {line}".rstrip() + "\n" for line in comments.splitlines())
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(header + yaml.safe_dump(document, sort_keys=False))


def read_experiment_file(path: Path) -> Experiment:
    return Experiment.from_file(Path(path))


def design_model_of(path: Path) -> PlatformParameters:
    """The ``design_model`` of a parameter file's controller."""
    return read_experiment_file(path).controller_config().design_model
