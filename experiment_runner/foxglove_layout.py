"""The layouts shipped in ``share/experiment_runner/foxglove/``, for both apps:

- ``servo.json``: the Foxglove app's format (``version``, ``userScripts``, ``content``), built
  with the Foxglove SDK's layout classes so that its panel configurations are the ones Foxglove
  reads;
- ``servo.lichtblick.json``: Lichtblick's (and Foxglove Studio 1.x's) ``LayoutData``
  (``configById``, ``layout``, ``globalVariables``, ``userNodes``, ``playbackConfig``), its panel
  configurations as Lichtblick's types declare them (``LICHTBLICK_PANEL_KEYS``);
- ``servo_replay.json`` and ``servo_replay.lichtblick.json``: the same without the control
  panels, for ``bag-player --foxglove`` (a replay has no parameters and no services).

Plots of the travel against its reference, the tracking error, the yaw, both motor forces
(commanded and applied) and the two scales' difference; the diagnostics; live, also the
parameters (live tuning through the bridge; the Foxglove app only: Lichtblick has its
Parameters panel disabled) and buttons for the platform services. The reference is one latched
JointTrajectory and a difference of two fields is not a message path, so a user script in the
layout samples the reference at each state's stamp and publishes the derived signals on
``/studio_script/servo``. Regenerate the shipped files with
``python -m experiment_runner.foxglove_layout ros/experiment_runner/foxglove``.
"""
import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import foxglove.layouts as fl

from platform_sim import contract

SCRIPT_TOPIC = "/studio_script/servo"
STATE = contract.STATE_TOPIC
TRAVEL, YAW, SCALE_1, SCALE_2 = contract.Y, contract.YAW, contract.SCALE_1, contract.SCALE_2

TRACKING_SCRIPT = f"""\
// The reference sampled at every state's stamp (the trajectory has one point per period, so
// linear interpolation between points is exact there), and the signals derived from the state.
import {{ Input }} from "./types.ts";

type Output = {{
  travel_m: number;
  reference_m: number;
  tracking_error_m: number;
  scales_difference_m: number;
}};

export const inputs = ["{contract.TRAJECTORY_TOPIC}", "{STATE}"];
export const output = "{SCRIPT_TOPIC}";

let times: number[] = [];
let travel: number[] = [];

function seconds(t: {{ sec: number; nanosec: number }}): number {{
  return t.sec + t.nanosec * 1e-9;
}}

function referenceAt(t: number): number {{
  const last = times.length - 1;
  if (last < 0) return NaN;
  if (t <= times[0]) return travel[0];
  if (t >= times[last]) return travel[last];
  let lo = 0, hi = last;
  while (hi - lo > 1) {{
    const mid = (lo + hi) >> 1;
    if (times[mid] <= t) lo = mid; else hi = mid;
  }}
  return travel[lo] + (t - times[lo]) / (times[hi] - times[lo]) * (travel[hi] - travel[lo]);
}}

export default function script(
  event: Input<"{contract.TRAJECTORY_TOPIC}"> | Input<"{STATE}">,
): Output | undefined {{
  if (event.topic === "{contract.TRAJECTORY_TOPIC}") {{
    const start = seconds(event.message.header.stamp);
    const column = event.message.joint_names.indexOf("platform_y");
    times = event.message.points.map((p) => start + seconds(p.time_from_start));
    travel = event.message.points.map((p) => p.positions[column]);
    return undefined;
  }}
  const position = event.message.position;
  const reference = referenceAt(seconds(event.message.header.stamp));
  return {{
    travel_m: position[{TRAVEL}],
    reference_m: reference,
    tracking_error_m: reference - position[{TRAVEL}],
    scales_difference_m: position[{SCALE_1}] - position[{SCALE_2}],
  }};
}}
"""


def _plot(title: str, *series: tuple[str, str], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
        show_legend=True, legend_display="floating", is_synced=True, y_axis_label=y_label,
        x_axis_val="timestamp", following_view_width=2.0))


def _column(*panels: fl.BasePanel) -> fl.SplitContainer:
    return fl.SplitContainer(direction="column",
                             items=[fl.SplitItem(content=p) for p in panels])


def _service_button(service: str, text: str, payload: str = "{}") -> fl.ServiceCallPanel:
    return fl.ServiceCallPanel(title=service, config=fl.ServiceCallConfig(
        service_name=service, request_payload=payload, button_text=text, layout="horizontal"))


SERVICE_BUTTONS = (("/platform/emergency_stop", "Emergency stop", "{}"),
                   ("/platform/reset_alarm", "Reset alarm", "{}"),
                   ("/platform/servo_on", "Servo on", '{"data": true}'))


def _plots() -> list[tuple[str, list[tuple[str, str]], str]]:
    """(title, [(message path, label)], y axis label) of each plot, top to bottom."""
    command = contract.COMMAND_TOPIC
    return [
        ("Travel and reference", [(f"{SCRIPT_TOPIC}.travel_m", "travel"),
                                  (f"{SCRIPT_TOPIC}.reference_m", "reference")], "m"),
        ("Tracking error", [(f"{SCRIPT_TOPIC}.tracking_error_m", "reference - travel")], "m"),
        ("Yaw", [(f"{STATE}.position[{YAW}]", "yaw")], "rad"),
        ("Motor forces", [(f"{command}.effort[0]", "motor 1 command"),
                          (f"{command}.effort[1]", "motor 2 command"),
                          (f"{STATE}.effort[{SCALE_1}]", "motor 1 applied"),
                          (f"{STATE}.effort[{SCALE_2}]", "motor 2 applied")], "N"),
        ("Scales' difference", [(f"{SCRIPT_TOPIC}.scales_difference_m", "scale 1 - scale 2")],
         "m")]


def servo_layout(replay: bool = False) -> fl.Layout:
    """The Foxglove app's layout; ``replay``: without the control panels."""
    plots = _column(*(_plot(title, *series, y_label=unit) for title, series, unit in _plots()))
    diagnostics = fl.DiagnosticsSummaryPanel(
        title="Diagnostics", config=fl.DiagnosticsSummaryConfig(
            topic_to_render=contract.DIAGNOSTICS_TOPIC, sort_by_level=True))
    side = diagnostics if replay else _column(
        diagnostics, fl.ParametersPanel(title="Parameters (live tuning)"),
        _column(*(_service_button(*button) for button in SERVICE_BUTTONS)))
    return fl.Layout(
        content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=2, content=plots), fl.SplitItem(proportion=1, content=side)]),
        user_scripts={"servo_signals": fl.UserScript(name="Servo signals",
                                                     source_code=TRACKING_SCRIPT)})


def layout_text(replay: bool = False) -> str:
    """The shipped servo.json's text (servo_replay.json's with ``replay``): the layout as JSON,
    indented to be read and diffed."""
    return json.dumps(json.loads(servo_layout(replay).to_json()), indent=2) + "\n"


# -- Lichtblick ---------------------------------------------------------------------------------
# The keys of Lichtblick's panel configurations, from its types (packages/suite-base/src/panels:
# Plot/utils/config.ts PlotConfig and PlotPath, DiagnosticSummary/types.ts, CallService/types.ts;
# the title key from util/layout.ts): (required, optional). Lichtblick keeps what it does not know
# and fills what is missing with defaults, so a wrong key is silently ignored: the test holds the
# layout to these.
LICHTBLICK_PANEL_KEYS = {
    "Plot": ({"paths", "showLegend", "legendDisplay", "showPlotValuesInLegend",
              "showXAxisLabels", "showYAxisLabels", "isSynced", "xAxisVal", "sidebarDimension"},
             {"minXValue", "maxXValue", "minYValue", "maxYValue", "xAxisPath",
              "followingViewWidth", "showSidebar", "sidebarWidth"}),
    "DiagnosticSummary": ({"minLevel", "pinnedIds", "topicToRender", "hardwareIdFilter"},
                          {"sortByLevel", "secondsUntilStale"}),
    "CallService": (set(), {"serviceName", "requestPayload", "layout", "buttonText",
                            "buttonTooltip", "buttonColor"}),
}
# Lichtblick's built-in panel types (packages/suite-base/src/panels/index.ts; its Parameters panel
# is commented out there)
LICHTBLICK_PANEL_TYPES = frozenset({
    "3D", "DiagnosticStatusPanel", "DiagnosticSummary", "Image", "Indicator", "Gauge", "Teleop",
    "map", "Plot", "PieChart", "Publish", "CallService", "RawMessages", "RosOut",
    "StateTransitions", "Table", "TopicGraph", "SourceInfo", "GlobalVariableSliderPanel",
    "NodePlayground", "Tab", "PlaybackPerformance"})
LICHTBLICK_PLOT_PATH_KEYS = ({"value", "enabled", "timestampMethod"},
                             {"color", "label", "showLine", "lineSize"})
LICHTBLICK_TIMESTAMP_METHODS = ("receiveTime", "headerStamp")
LICHTBLICK_TITLE_KEYS = ("lichtblickPanelTitle", "foxglovePanelTitle")  # now, and before 1.x
# Lichtblick's user scripts import their generated types as "./types"
LICHTBLICK_TRACKING_SCRIPT = TRACKING_SCRIPT.replace('from "./types.ts"', 'from "./types"')


def _titled(title: str, config: dict) -> dict:
    return {**config, **dict.fromkeys(LICHTBLICK_TITLE_KEYS, title)}


def _mosaic(ids: list[str], direction: str):
    """A react-mosaic tree of ``ids`` side by side along ``direction``, in equal parts."""
    if len(ids) == 1:
        return ids[0]
    return {"direction": direction, "first": ids[0],
            "second": _mosaic(ids[1:], direction), "splitPercentage": 100 / len(ids)}


def lichtblick_layout(replay: bool = False) -> dict:
    """The layout as Lichtblick's LayoutData (``replay``: without the service buttons)."""
    config_by_id, plot_ids = {}, []
    for k, (title, series, _unit) in enumerate(_plots()):
        plot_ids.append(panel_id := f"Plot!servo{k}")
        config_by_id[panel_id] = _titled(title, {
            "paths": [{"value": path, "label": label, "enabled": True,
                       "timestampMethod": "receiveTime"} for path, label in series],
            "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": False,
            "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
            "xAxisVal": "timestamp", "followingViewWidth": 2.0, "sidebarDimension": 240})
    config_by_id["DiagnosticSummary!servo"] = _titled("Diagnostics", {
        "minLevel": 0, "pinnedIds": [], "topicToRender": contract.DIAGNOSTICS_TOPIC,
        "hardwareIdFilter": "", "sortByLevel": True})
    side = ["DiagnosticSummary!servo"]
    if not replay:
        for k, (service, text, payload) in enumerate(SERVICE_BUTTONS):
            side.append(panel_id := f"CallService!servo{k}")
            config_by_id[panel_id] = _titled(service, {
                "serviceName": service, "requestPayload": payload, "layout": "horizontal",
                "buttonText": text})
    return {"configById": config_by_id,
            "layout": {"direction": "row", "first": _mosaic(plot_ids, "column"),
                       "second": _mosaic(side, "column"), "splitPercentage": 200 / 3},
            "globalVariables": {},
            "userNodes": {"servo_signals": {"name": "Servo signals",
                                            "sourceCode": LICHTBLICK_TRACKING_SCRIPT}},
            "playbackConfig": {"speed": 1.0}}


def lichtblick_problems(layout: object) -> list[str]:
    """What keeps ``layout`` from being the LayoutData Lichtblick imports as meant (its
    ``useLayoutTransfer`` takes any JSON object as LayoutData, so nothing is refused there: a
    Foxglove-format file imports as an empty layout). Checked against Lichtblick's types
    (context/CurrentLayoutContext/actions.ts LayoutData, types/panels.ts, the panel configs
    above): the empty list if it is one."""
    if not isinstance(layout, dict):
        return ["not a JSON object"]
    problems = [f"no {key}" for key, kind in (("configById", dict), ("globalVariables", dict),
                                               ("userNodes", dict), ("playbackConfig", dict))
                if not isinstance(layout.get(key), kind)]
    if problems:
        return problems
    speed = layout["playbackConfig"].get("speed")
    if not isinstance(speed, int | float) or isinstance(speed, bool):
        problems.append("playbackConfig.speed is not a number")
    for name, script in layout["userNodes"].items():
        if not (isinstance(script, dict) and isinstance(script.get("name"), str)
                and isinstance(script.get("sourceCode"), str)
                and script.get("mode", "readOnly") in ("readOnly", "hidden")):
            problems.append(f"userNodes.{name} is not a UserScript")

    def mosaic(node, where: str) -> None:
        if isinstance(node, str):
            return
        if not (isinstance(node, dict) and node.get("direction") in ("row", "column")
                and {"first", "second"} <= node.keys()
                and isinstance(node.get("splitPercentage", 50), int | float)):
            problems.append(f"{where} is not a mosaic node")
            return
        mosaic(node["first"], f"{where}.first")
        mosaic(node["second"], f"{where}.second")
    mosaic(layout.get("layout"), "layout")
    if problems:
        return problems
    leaves = list(mosaic_leaves(layout.get("layout")))
    if len(set(leaves)) != len(leaves):
        problems.append("a panel id appears twice in layout")
    if set(leaves) != layout["configById"].keys():
        problems.append(f"panels without a config or configs without a panel: "
                        f"{sorted(set(leaves) ^ layout['configById'].keys())}")
    for panel_id in leaves:
        problems += [f"{panel_id}: {p}" for p in _panel_problems(
            panel_id.split("!")[0], layout["configById"].get(panel_id, {}))]
    return problems


def _keys_problems(config: dict, required: set[str], optional: set[str]) -> list[str]:
    known = required | optional | set(LICHTBLICK_TITLE_KEYS)
    return ([f"missing {k}" for k in sorted(required - config.keys())]
            + [f"unknown key {k}" for k in sorted(config.keys() - known)])


def _panel_problems(kind: str, config: dict) -> list[str]:
    if kind not in LICHTBLICK_PANEL_TYPES:
        return [f"no panel type {kind!r} in Lichtblick"]
    if kind not in LICHTBLICK_PANEL_KEYS:
        return []
    problems = _keys_problems(config, *LICHTBLICK_PANEL_KEYS[kind])
    if kind == "Plot":
        for k, path in enumerate(config.get("paths", [])):
            problems += [f"paths[{k}]: {p}" for p in _keys_problems(path,
                                                                     *LICHTBLICK_PLOT_PATH_KEYS)]
            if path.get("timestampMethod") not in LICHTBLICK_TIMESTAMP_METHODS:
                problems.append(f"paths[{k}].timestampMethod {path.get('timestampMethod')!r}")
        if config.get("legendDisplay") not in ("floating", "top", "left", "none"):
            problems.append(f"legendDisplay {config.get('legendDisplay')!r}")
        if config.get("xAxisVal") not in ("timestamp", "index", "custom", "currentCustom"):
            problems.append(f"xAxisVal {config.get('xAxisVal')!r}")
    if kind == "CallService":
        if config.get("layout", "vertical") not in ("vertical", "horizontal"):
            problems.append(f"layout {config.get('layout')!r}")
        try:
            json.loads(config.get("requestPayload", "{}"))
        except json.JSONDecodeError as exc:
            problems.append(f"requestPayload is not JSON: {exc}")
    return problems


def lichtblick_layout_text(replay: bool = False) -> str:
    return json.dumps(lichtblick_layout(replay), indent=2) + "\n"


SHIPPED = {"servo.json": lambda: layout_text(),
           "servo_replay.json": lambda: layout_text(replay=True),
           "servo.lichtblick.json": lambda: lichtblick_layout_text(),
           "servo_replay.lichtblick.json": lambda: lichtblick_layout_text(replay=True)}


def panels(node: dict) -> Iterator[dict]:
    """Every panel of a layout's ``content`` tree (JSON, as Foxglove stores it)."""
    if node.get("type") == "panel":
        yield node
    for child in node.get("items", []):
        yield from panels(child["content"])


def mosaic_leaves(node) -> Iterator[str]:
    """The panel ids of a react-mosaic tree (Lichtblick's ``layout``)."""
    if isinstance(node, str):
        yield node
    elif node is not None:
        yield from mosaic_leaves(node["first"])
        yield from mosaic_leaves(node["second"])


def panel_configs(layout: dict) -> Iterator[tuple[str, dict]]:
    """(panel type, config) of every panel of a layout of either format."""
    if "configById" in layout:
        for panel_id in mosaic_leaves(layout.get("layout")):
            yield panel_id.split("!")[0], layout["configById"].get(panel_id, {})
    else:
        for panel in panels(layout["content"]):
            yield panel["panelType"], panel.get("config", {})


def layout_topics(layout: dict) -> set[str]:
    """The topics a layout (JSON, either format) subscribes to on a connection: the topics of its
    panels' message paths and topic settings, and its user scripts' inputs, less the scripts'
    outputs (the app computes those itself). What a client with this layout makes the bridge
    read."""
    read, derived = set(), set()
    for _, config in panel_configs(layout):
        read.update(path["value"].partition(".")[0] for path in config.get("paths", []))
        read.update(v for k, v in config.items() if k.startswith("topic") and isinstance(v, str))
    scripts = layout.get("userScripts", layout.get("userNodes", {}))
    for script in scripts.values():
        source = script["sourceCode"]
        inputs = re.search(r"export const inputs = \[([^\]]*)\]", source)
        read.update(re.findall(r'"([^"]+)"', inputs.group(1)) if inputs else ())
        derived.update(re.findall(r'export const output = "([^"]+)"', source))
    return read - derived


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print("usage: python -m experiment_runner.foxglove_layout DIRECTORY (writes "
              f"{', '.join(SHIPPED)})", file=sys.stderr)
        return 2
    for name, text in SHIPPED.items():
        (Path(argv[0]) / name).write_text(text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
