"""The shipped layouts, for the Foxglove app and for Lichtblick, live and replay: installed, what
the builder makes, in each app's format (Foxglove's as its SDK's layout classes write it,
Lichtblick's LayoutData as its types declare it), and every plotted path a field the graph
publishes (or the layout's own script derives)."""
import copy
import inspect
import json
import re
from pathlib import Path

import foxglove.layouts as fl
import pytest
from ament_index_python.packages import get_package_share_directory

from experiment_runner.foxglove_bridge import CONTRACT_TOPICS, SERVICES
from experiment_runner.foxglove_layout import (
    LICHTBLICK_TRACKING_SCRIPT,
    SCRIPT_TOPIC,
    SHIPPED,
    TRACKING_SCRIPT,
    layout_topics,
    lichtblick_layout,
    lichtblick_problems,
    panel_configs,
)
from platform_sim import contract

SOURCE = Path(__file__).parents[2] / "ros/experiment_runner/foxglove"
FOXGLOVE_PANEL_TYPES = set(re.findall(r'"panelType": "(\w+)"', inspect.getsource(fl)))
CONTROL = {"Parameters", "ServiceCall", "CallService"}


def shipped(name: str) -> dict:
    return json.loads((SOURCE / name).read_text())


@pytest.mark.parametrize("name", SHIPPED)
def test_the_installed_layout_is_the_shipped_one_and_what_the_builder_makes(name):
    installed = Path(get_package_share_directory("experiment_runner")) / "foxglove" / name
    assert installed.read_text() == (SOURCE / name).read_text() == SHIPPED[name]()


@pytest.mark.parametrize("name", ["servo.json", "servo_replay.json"])
def test_the_foxglove_layouts_are_in_the_foxglove_apps_format(name):
    layout = shipped(name)
    assert set(layout) == {"version", "userScripts", "content"}
    kinds = {kind for kind, _ in panel_configs(layout)}
    assert kinds <= FOXGLOVE_PANEL_TYPES, kinds - FOXGLOVE_PANEL_TYPES
    assert lichtblick_problems(layout)  # not Lichtblick's: it would open it empty


@pytest.mark.parametrize("name", ["servo.lichtblick.json", "servo_replay.lichtblick.json"])
def test_the_lichtblick_layouts_are_lichtblicks_layout_data(name):
    layout = shipped(name)
    assert lichtblick_problems(layout) == []
    assert {kind for kind, _ in panel_configs(layout)} <= {"Plot", "DiagnosticSummary",
                                                           "CallService"}
    assert 'from "./types"' in layout["userNodes"]["servo_signals"]["sourceCode"]


def test_the_lichtblick_check_finds_what_lichtblick_would_not_read():
    good = lichtblick_layout()
    for spoil, expected in [
            (lambda d: d.pop("playbackConfig"), "no playbackConfig"),
            (lambda d: d["configById"]["Plot!servo0"].pop("paths"), "Plot!servo0: missing paths"),
            (lambda d: d["configById"]["Plot!servo0"].update(yAxisLabel="m"),
             "Plot!servo0: unknown key yAxisLabel"),
            (lambda d: d["configById"]["Plot!servo0"]["paths"][0].update(
                timestampMethod="stamp"), "Plot!servo0: paths[0].timestampMethod 'stamp'"),
            (lambda d: d["configById"].update({"Parameters!x": {}}),
             "panels without a config or configs without a panel: ['Parameters!x']"),
            (lambda d: d.update(layout={"direction": "row", "first": "Parameters!x",
                                        "second": "Plot!servo0"}), "no panel type"),
            (lambda d: d["configById"]["CallService!servo0"].update(requestPayload="{"),
             "requestPayload is not JSON")]:
        spoiled = copy.deepcopy(good)
        spoil(spoiled)
        problems = lichtblick_problems(spoiled)
        assert any(expected in p for p in problems), (expected, problems)


@pytest.mark.parametrize("live, replay", [("servo.json", "servo_replay.json"),
                                          ("servo.lichtblick.json",
                                           "servo_replay.lichtblick.json")])
def test_both_apps_get_the_same_plots_and_the_replay_no_control(live, replay):
    def plotted(layout):
        return [[p["value"] for p in config.get("paths", [])]
                for kind, config in panel_configs(layout) if kind == "Plot"]
    live_layout, replay_layout = shipped(live), shipped(replay)
    assert plotted(live_layout) == plotted(replay_layout) == plotted(shipped("servo.json"))
    assert not {kind for kind, _ in panel_configs(replay_layout)} & CONTROL
    services = [config["serviceName"] for kind, config in panel_configs(live_layout)
                if kind in CONTROL and "serviceName" in config]
    assert sorted(services) == sorted(SERVICES)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_panel_reads_a_topic_the_graph_has(name):
    layout = shipped(name)
    script_fields = set(re.findall(r"^\s+(\w+): number;", TRACKING_SCRIPT, re.MULTILINE))
    plots = 0
    for kind, config in panel_configs(layout):
        plots += kind == "Plot"
        for series in config.get("paths", []):
            topic, _, field = series["value"].partition(".")
            if topic == SCRIPT_TOPIC:
                assert field in script_fields, series
                continue
            assert topic in (contract.STATE_TOPIC, contract.COMMAND_TOPIC), series
            _, index = re.fullmatch(r"(position|effort)\[(\d)\]", field).groups()
            entries = (contract.STATE_JOINTS if topic == contract.STATE_TOPIC
                       else contract.MOTOR_JOINTS)
            assert int(index) < len(entries), series
        if kind in ("ServiceCall", "CallService"):
            assert config["serviceName"] in SERVICES
    assert plots == 5
    for script in (TRACKING_SCRIPT, LICHTBLICK_TRACKING_SCRIPT):
        assert f'"{contract.TRAJECTORY_TOPIC}", "{contract.STATE_TOPIC}"' in script
    assert contract.TRAJECTORY_TOPIC in CONTRACT_TOPICS


@pytest.mark.parametrize("name", SHIPPED)
def test_the_layout_reads_two_per_step_topics_and_not_its_scripts_output(name):
    """What a client with a shipped layout subscribes to (benchmark (g)'s ``layout`` client):
    the per-step state and command, not /clock; the script's output is the app's."""
    topics = layout_topics(shipped(name))
    assert topics == {contract.STATE_TOPIC, contract.COMMAND_TOPIC, contract.TRAJECTORY_TOPIC,
                      contract.DIAGNOSTICS_TOPIC}, topics
    assert topics <= CONTRACT_TOPICS.keys()
