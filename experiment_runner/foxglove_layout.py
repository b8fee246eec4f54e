"""The Foxglove layout shipped as ``share/experiment_runner/foxglove/servo.json``, built with the
Foxglove SDK's layout classes so that its panel configurations are the ones Foxglove reads.

Plots of the travel against its reference, the tracking error, the yaw, both motor forces
(commanded and applied) and the two scales' difference; the diagnostics, the parameters (live
tuning through the bridge) and buttons for the platform services. The reference is one latched
JointTrajectory and a difference of two fields is not a message path, so a user script in the
layout samples the reference at each state's stamp and publishes the derived signals on
``/studio_script/servo``. Regenerate the shipped file with
``python -m experiment_runner.foxglove_layout ros/experiment_runner/foxglove/servo.json``.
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


def servo_layout() -> fl.Layout:
    command = contract.COMMAND_TOPIC
    plots = _column(
        _plot("Travel and reference", (f"{SCRIPT_TOPIC}.travel_m", "travel"),
              (f"{SCRIPT_TOPIC}.reference_m", "reference"), y_label="m"),
        _plot("Tracking error", (f"{SCRIPT_TOPIC}.tracking_error_m", "reference - travel"),
              y_label="m"),
        _plot("Yaw", (f"{STATE}.position[{YAW}]", "yaw"), y_label="rad"),
        _plot("Motor forces", (f"{command}.effort[0]", "motor 1 command"),
              (f"{command}.effort[1]", "motor 2 command"),
              (f"{STATE}.effort[{SCALE_1}]", "motor 1 applied"),
              (f"{STATE}.effort[{SCALE_2}]", "motor 2 applied"), y_label="N"),
        _plot("Scales' difference", (f"{SCRIPT_TOPIC}.scales_difference_m", "scale 1 - scale 2"),
              y_label="m"))
    side = _column(
        fl.DiagnosticsSummaryPanel(title="Diagnostics", config=fl.DiagnosticsSummaryConfig(
            topic_to_render=contract.DIAGNOSTICS_TOPIC, sort_by_level=True)),
        fl.ParametersPanel(title="Parameters (live tuning)"),
        _column(_service_button("/platform/emergency_stop", "Emergency stop"),
                _service_button("/platform/reset_alarm", "Reset alarm"),
                _service_button("/platform/servo_on", "Servo on", '{"data": true}')))
    return fl.Layout(
        content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=2, content=plots), fl.SplitItem(proportion=1, content=side)]),
        user_scripts={"servo_signals": fl.UserScript(name="Servo signals",
                                                     source_code=TRACKING_SCRIPT)})


def layout_text() -> str:
    """The shipped file's text: the layout as JSON, indented to be read and diffed."""
    return json.dumps(json.loads(servo_layout().to_json()), indent=2) + "\n"


def panels(node: dict) -> Iterator[dict]:
    """Every panel of a layout's ``content`` tree (JSON, as Foxglove stores it)."""
    if node.get("type") == "panel":
        yield node
    for child in node.get("items", []):
        yield from panels(child["content"])


def layout_topics(layout: dict) -> set[str]:
    """The topics a layout (JSON) subscribes to on a connection: the topics of its panels'
    message paths and topic settings, and its user scripts' inputs, less the scripts' outputs
    (Foxglove computes those itself). What a client with this layout makes the bridge read."""
    read, derived = set(), set()
    for panel in panels(layout["content"]):
        config = panel.get("config", {})
        read.update(path["value"].partition(".")[0] for path in config.get("paths", []))
        read.update(v for k, v in config.items() if k.startswith("topic") and isinstance(v, str))
    for script in layout.get("userScripts", {}).values():
        source = script["sourceCode"]
        inputs = re.search(r"export const inputs = \[([^\]]*)\]", source)
        read.update(re.findall(r'"([^"]+)"', inputs.group(1)) if inputs else ())
        derived.update(re.findall(r'export const output = "([^"]+)"', source))
    return read - derived


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m experiment_runner.foxglove_layout OUTPUT.json", file=sys.stderr)
        return 2
    Path(argv[0]).write_text(layout_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
