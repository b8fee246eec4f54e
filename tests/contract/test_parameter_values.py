"""Every parameter value a node can hold survives ROS's own YAML: a params file, ``-p name:=v``
and a ``ros2 param dump`` give back the same type (rcl reads a bare y, n, on, ... as a boolean
and a bare number as a number, and PyYAML, which ros2 param dump uses, leaves y and n bare)."""
import dataclasses
import typing

import pytest

from platform_sim.config import PlantConfig
from platform_sim.parameter_spec import field_spec, flat_parameters
from servo_controller.registry import CONTROLLERS

# rcl_yaml_param_parser's words for booleans, case as it accepts them
RCL_BOOLEANS = {"y", "Y", "yes", "Yes", "YES", "n", "N", "no", "No", "NO", "true", "True",
                "TRUE", "false", "False", "FALSE", "on", "On", "ON", "off", "Off", "OFF"}
PARAMETER_SETS = [PlantConfig] + [spec.params_cls for spec in CONTROLLERS.values()]


def string_values(cls: type):
    """(field name, every value it may take) of each string field, nested ones included."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from string_values(hints[f.name])
        elif hints[f.name] is str:
            yield f.name, {f.default, *(field_spec(f)["choices"] or ())}


def reads_as_a_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("cls", PARAMETER_SETS, ids=lambda c: c.__name__)
def test_every_string_value_reads_back_as_a_string(cls):
    for name, values in string_values(cls):
        for value in values:
            assert value not in RCL_BOOLEANS and not reads_as_a_number(value), (name, value)


@pytest.mark.parametrize("cls", PARAMETER_SETS, ids=lambda c: c.__name__)
def test_no_parameter_defaults_to_an_empty_array(cls):
    empty = [k for k, v in flat_parameters(cls()).items() if isinstance(v, list) and not v]
    assert not empty  # a ROS parameter cannot hold one: it would be left unset
