"""The shipped Foxglove layout: installed, what its builder makes, and every plotted path a
field the graph publishes (or the layout's own script derives)."""
import json
import re
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

from experiment_runner.foxglove_bridge import CONTRACT_TOPICS, SERVICES
from experiment_runner.foxglove_layout import (
    SCRIPT_TOPIC,
    TRACKING_SCRIPT,
    layout_text,
    layout_topics,
    panels,
)
from platform_sim import contract

SHIPPED = Path(__file__).parents[2] / "ros/experiment_runner/foxglove/servo.json"


def test_the_installed_layout_is_the_shipped_one_and_what_the_builder_makes():
    installed = Path(get_package_share_directory("experiment_runner")) / "foxglove/servo.json"
    assert installed.read_text() == SHIPPED.read_text() == layout_text()


def test_every_panel_reads_a_topic_the_graph_has():
    layout = json.loads(SHIPPED.read_text())
    found = list(panels(layout["content"]))
    kinds = [p["panelType"] for p in found]
    assert sorted(kinds) == sorted(["Plot"] * 5 + ["DiagnosticsSummary", "Parameters"]
                                   + ["ServiceCall"] * len(SERVICES)), kinds
    script_fields = set(re.findall(r"^\s+(\w+): number;", TRACKING_SCRIPT, re.MULTILINE))
    for panel in found:
        for series in panel.get("config", {}).get("paths", []):
            topic, _, field = series["value"].partition(".")
            if topic == SCRIPT_TOPIC:
                assert field in script_fields, series
                continue
            assert topic in (contract.STATE_TOPIC, contract.COMMAND_TOPIC), series
            _, index = re.fullmatch(r"(position|effort)\[(\d)\]", field).groups()
            entries = (contract.STATE_JOINTS if topic == contract.STATE_TOPIC
                       else contract.MOTOR_JOINTS)
            assert int(index) < len(entries), series
        if panel["panelType"] == "ServiceCall":
            assert panel["config"]["serviceName"] in SERVICES
    assert f'"{contract.TRAJECTORY_TOPIC}", "{contract.STATE_TOPIC}"' in TRACKING_SCRIPT
    assert contract.TRAJECTORY_TOPIC in CONTRACT_TOPICS


def test_the_layout_reads_two_per_step_topics_and_not_its_scripts_output():
    """What a Foxglove client with the shipped layout subscribes to (benchmark (g)'s ``layout``
    client): the per-step state and command, not /clock; the script's output is Foxglove's."""
    topics = layout_topics(json.loads(SHIPPED.read_text()))
    assert topics == {contract.STATE_TOPIC, contract.COMMAND_TOPIC, contract.TRAJECTORY_TOPIC,
                      contract.DIAGNOSTICS_TOPIC}, topics
    assert topics <= CONTRACT_TOPICS.keys()
