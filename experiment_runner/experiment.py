"""An experiment: plant configuration, controller, reference, as one validated object (no rclpy).

Loaded from a YAML file (or built in code), checked before anything starts (unknown keys,
out-of-range values, a reference beyond the travel or the force the drives can give), and
serialised completely into the bag so that a run can be repeated from the bag alone.
"""
import dataclasses
import json
import platform as host
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim.config import PlantConfig
from platform_sim.parameter_spec import build_dataclass, flat_parameters
from servo_controller.reference import SampledTrajectory
from servo_controller.registry import CONTROLLERS, NODE_PARAMETERS, ControllerSpec


@dataclass(frozen=True)
class Experiment:
    name: str
    # A name from servo_controller.registry; "external": a user's executable the runner starts;
    # "remote": a controller started by someone else (another host, by hand), which the runner
    # only waits for in its domain.
    controller: str = "pdf"
    plant: PlantConfig = field(default_factory=PlantConfig)
    controller_parameters: dict[str, Any] = field(default_factory=dict)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    # A user's own controller node: any executable that follows the topic contract.
    external_package: str = ""
    external_executable: str = ""

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "_-" for c in self.name):
            raise ValueError(f"name: {self.name!r} must be letters, digits, '_' or '-'")
        if self.controller == "external":
            if not (self.external_package and self.external_executable):
                raise ValueError("controller: 'external' needs external_package and "
                                 "external_executable")
        elif self.controller not in CONTROLLERS and self.controller != "remote":
            raise ValueError(f"controller: unknown controller {self.controller!r}; known: "
                             f"{', '.join(sorted(CONTROLLERS))}, external, remote")
        elif self.spec is not None:
            self.controller_config()  # raises ValueError naming a bad parameter
        self.check_reference()

    @property
    def spec(self) -> ControllerSpec | None:
        return CONTROLLERS.get(self.controller)

    @property
    def period_s(self) -> float:
        return self.plant.loop.period_s

    @property
    def steps(self) -> int:
        return int(round(self.trajectory.total_duration_s / self.period_s))

    def controller_config(self):
        """The built-in controller's parameter dataclass (defaults filled in)."""
        law = {k: v for k, v in self.controller_parameters.items() if k not in NODE_PARAMETERS}
        try:
            return build_dataclass(self.spec.params_cls, law)
        except ValueError as exc:
            raise ValueError(f"controller_parameters.{exc}") from None

    def reference(self) -> SampledTrajectory:
        return sample(self.trajectory, self.period_s)

    def check_reference(self) -> None:
        """Refuse a reference the machine cannot follow, before the run starts."""
        ref = self.reference()
        limit = self.plant.platform.travel_limit_m
        peak = float(np.max(np.abs(ref.position[:, 0])) + abs(self.plant.initial_platform_y_m))
        if peak > limit:
            raise ValueError(f"trajectory: reaches {peak * 1e3:.1f} mm, beyond the travel "
                             f"limit of {limit * 1e3:.1f} mm")
        force = self.plant.platform.mass_kg * float(np.max(np.abs(ref.acceleration[:, 0])))
        available = 2 * self.plant.drive.force_limit_n
        if force > available:
            raise ValueError(f"trajectory: needs {force:.0f} N of acceleration force, more "
                             f"than the two drives' {available:.0f} N")

    def plant_parameters(self) -> dict[str, Any]:
        return flat_parameters(self.plant)

    def controller_ros_parameters(self) -> dict[str, Any]:
        if self.spec is None:
            return {**self.controller_parameters, "period_s": self.period_s}
        node = {k: self.controller_parameters.get(k, v) for k, v in NODE_PARAMETERS.items()}
        return {**flat_parameters(self.controller_config()), **node, "period_s": self.period_s}

    def to_dict(self) -> dict[str, Any]:
        """The complete configuration: with it, ``from_dict`` repeats the run."""
        return {"name": self.name, "controller": self.controller,
                "plant": self.plant_parameters(),
                "controller_parameters": self._complete_controller_parameters(),
                "trajectory": dataclasses.asdict(self.trajectory),
                "external_package": self.external_package,
                "external_executable": self.external_executable}

    def _complete_controller_parameters(self) -> dict[str, Any]:
        if self.spec is None:
            return dict(self.controller_parameters)
        return {k: v for k, v in self.controller_ros_parameters().items() if k != "period_s"}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Experiment":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown key in the experiment")
        if "name" not in data:
            raise ValueError("name: every experiment needs a name")
        args = dict(data)
        for section, section_cls in (("plant", PlantConfig), ("trajectory", TrajectorySpec)):
            try:
                args[section] = build_dataclass(section_cls, data.get(section) or {})
            except ValueError as exc:
                raise ValueError(f"{section}.{exc}") from None
        args["controller_parameters"] = dict(data.get("controller_parameters") or {})
        return cls(**args)

    @classmethod
    def from_file(cls, path: Path) -> "Experiment":
        return from_yaml_file(cls.from_dict, path, "experiment")

    def with_changes(self, **changes: Any) -> "Experiment":
        return dataclasses.replace(self, **changes)


def from_yaml_file(build, path: Path, kind: str):
    """``build(mapping)`` of a YAML file; a ValueError that names the file for any problem."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {kind} file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})".replace("\n", " ")) from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: {'an' if kind[0] in 'aeiou' else 'a'} {kind} file must be "
                         "a mapping")
    try:
        return build(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


SECTIONS = ("plant", "controller_parameters", "trajectory")  # the nested parts of an experiment


def set_setting(data: dict, dotted: str, value: Any) -> None:
    """Set one setting of an experiment's dict by its ``--set`` name (``plant.drive.x``)."""
    section, _, rest = dotted.partition(".")
    if not rest or section not in SECTIONS:
        data[dotted] = value
        return
    data.setdefault(section, {})
    data[section][rest] = value


def setting_names(experiment: Experiment) -> set[str]:
    """Every ``--set`` name the experiment has (its complete configuration's keys)."""
    complete = experiment.to_dict()
    names = {key for key in complete if key not in SECTIONS}
    return names | {f"{section}.{key}" for section in SECTIONS for key in complete[section]}


def versions() -> dict[str, str]:
    out = {"python": host.python_version()}
    for dist in ("servo-emulator", "ros-jazzy-rclpy", "numpy", "scipy", "mcap"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def configuration_json(experiment: Experiment) -> str:
    """What goes into the bag: the experiment, plus the versions that ran it."""
    return json.dumps({"experiment": experiment.to_dict(), "versions": versions(),
                       "rmw": "rmw_fastrtps_cpp"}, sort_keys=True)
