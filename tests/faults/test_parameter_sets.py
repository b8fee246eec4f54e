"""Parameter sets through the nodes' real parameter services (as ``ros2 param set`` makes them):
a valid set shows in the next states or commands, an invalid one is refused with its parameter
and reason and changes nothing, a read-only one says so, and the node keeps running."""
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import DescribeParameters, GetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from experiment_runner.testing import latest_status
from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.config import LOCKSTEP_TICK_S
from platform_sim.contract import PlatformMeasurement
from platform_sim.loop_entities import PER_STEP_QOS
from servo_controller.registry import CONTROLLERS

pytestmark = pytest.mark.graph


def refused(results, *words: str) -> bool:
    return all(not r.successful for r in results) and all(
        w in " ".join(r.reason for r in results) for w in words)


def describe(ros_graph, node: str, *names: str):
    return ros_graph.call(f"{node}/describe_parameters", DescribeParameters,
                          DescribeParameters.Request(names=list(names))).descriptors


def get(ros_graph, node: str, name: str):
    return ros_graph.call(f"{node}/get_parameters", GetParameters,
                          GetParameters.Request(names=[name])).values[0].double_value


def test_plant_parameter_sets_apply_from_the_next_step_or_are_refused(ros_graph):
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, PER_STEP_QOS, raw=True)
    ros_graph.start_plant(fidelity="analytical")
    # +-50 N alternating each period: the platform only trembles, the drives stay busy.
    ros_graph.act_as_controller(lambda m: np.full(2, 50.0 if m.time_ns // 1_000_000 % 2 else
                                                  -50.0))
    ros_graph.wait_for(lambda: len(states) > 50, 30, "the loop to run")

    def peak_force_after(count: int) -> float:
        ros_graph.wait_for(lambda: len(states) > count + 50, 30, "50 more states")
        return max(abs(messages.decode_state(s).applied_force_n).max()
                   for s in states[count + 2:count + 50])

    assert peak_force_after(len(states)) > 40.0
    ok = ros_graph.set_parameters("/platform_sim", {"drive.force_limit_n": 10.0})
    assert ok[0].successful, ok[0].reason
    # Clamped to 10 N: the current loop (tau = 0.16 ms) swings from -10 to 10 - 20 e^(-T/tau).
    assert 9.9 < peak_force_after(len(states)) <= 10.0
    assert get(ros_graph, "/platform_sim", "drive.force_limit_n") == 10.0

    # Refused, each naming the parameter and why; nothing changes.
    assert refused(ros_graph.set_parameters("/platform_sim",
                                            {"drive.computation_delay_s": 0.0025}),
                   "computation_delay_s: 0.0025 s is longer than 2 control periods")
    assert refused(ros_graph.set_parameters("/platform_sim", {"drive.force_limit_n": -1.0}),
                   "force_limit_n")
    assert refused(ros_graph.set_parameters("/platform_sim", {"fidelity": "high_fidelity"}),
                   "fidelity", "read-only")
    assert refused(ros_graph.set_parameters("/platform_sim", {"loop.period_s": 0.002}),
                   "period_s", "read-only")
    # Atomically: one bad member refuses the whole set.
    assert refused(ros_graph.set_parameters(
        "/platform_sim", {"drive.force_limit_n": 20.0, "drive.computation_delay_s": 0.005},
        atomically=True), "computation_delay_s")
    assert get(ros_graph, "/platform_sim", "drive.force_limit_n") == 10.0
    assert 9.9 < peak_force_after(len(states)) <= 10.0  # alive, and unchanged
    fidelity, limit, delay = describe(ros_graph, "/platform_sim", "fidelity",
                                      "drive.force_limit_n", "drive.computation_delay_s")
    assert fidelity.read_only and not limit.read_only
    assert "at most 2 control periods" in delay.description

    def pushing_with_the_command_before_last(count: int) -> bool:
        """Whether each state's force has the sign of the command answering the state two
        steps back (alternating commands: a delay of 1.5 periods), else the one before."""
        ros_graph.wait_for(lambda: len(states) > count + 50, 30, "50 more states")
        decoded = [messages.decode_state(s) for s in states[count + 2:count + 50]]
        return all(bool((m.applied_force_n > 0.0).all()) == (m.time_ns // 1_000_000 % 2 == 1)
                   for m in decoded)

    assert not pushing_with_the_command_before_last(len(states))
    ok = ros_graph.set_parameters("/platform_sim", {"drive.computation_delay_s": 0.0015})
    assert ok[0].successful, ok[0].reason
    assert pushing_with_the_command_before_last(len(states))


INVALID_DESIGNS = {"smc": ("sliding_pole_travel", 5.0, "SMC design fails its checks"),
                   "pdf": ("pk2v", 500.0, "PDF linear closed loop is unstable")}


@pytest.mark.parametrize("controller", sorted(INVALID_DESIGNS))
def test_controller_gain_sets_are_transactions(ros_graph, controller):
    node = f"/{CONTROLLERS[controller].node_name}"
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=10), 1e-3))
    ros_graph.start_controller(controller)
    n = len(contract.STATE_JOINTS)
    position = np.zeros(n)
    position[contract.Y] = 0.001  # 1 mm off the held reference
    velocity = np.zeros(n)
    velocity[contract.Y] = 0.05
    step = [0]

    def answer() -> np.ndarray:
        """Send the next state; the controller's answer to it."""
        step[0] += 1
        stamp_ns = step[0] * 1_000_000
        m = PlatformMeasurement(stamp_ns, position, velocity, np.zeros(2))
        states.publish(messages.encode_state(m))
        ros_graph.wait_for(lambda: any(messages.decode_command(c)[0] == stamp_ns
                                       for c in commands), 30, f"the answer to step {step[0]}")
        return next(f for t, f in map(messages.decode_command, commands) if t == stamp_ns)

    ros_graph.wait_for(lambda: latest_status(diagnostics, node[1:]).get("_message") == "running",
                       30, "the controller to have its reference")
    assert abs(answer()).max() > 2.0
    ok = ros_graph.set_parameters(node, {"force_limit_n": 1.0})
    assert ok[0].successful, ok[0].reason
    assert abs(answer()).max() == pytest.approx(1.0)  # the next command shows it
    name, value, reason = INVALID_DESIGNS[controller]
    assert refused(ros_graph.set_parameters(node, {name: value}), f"{name}: {reason}",
                   "allow_unstable_design")
    assert refused(ros_graph.set_parameters(node, {"period_s": 0.002}), "read-only")
    assert refused(ros_graph.set_parameters(node, {"following_error_limit_m": -1.0}),
                   "following_error_limit_m")
    assert abs(answer()).max() == pytest.approx(1.0)  # alive, and nothing changed
    (period,) = describe(ros_graph, node, "period_s")
    assert period.read_only


def test_the_handshake_resends_the_first_state_at_its_interval(ros_graph):
    """No controller answers: the plant re-sends step 0 every ``loop.handshake_interval_s`` (on
    its 20 ms tick), also once its loop has idled past the per-step loop's 1 s (whose own
    housekeeping then slows to 100 ms); an interval below the tick is refused, not ignored."""
    arrivals: list[float] = []
    ros_graph.probe.create_subscription(JointState, contract.STATE_TOPIC,
                                        lambda _: arrivals.append(time.monotonic()),
                                        PER_STEP_QOS, raw=True)
    ros_graph.start_plant(fidelity="analytical", **{"loop.handshake_interval_s": LOCKSTEP_TICK_S})
    ros_graph.wait_for(lambda: len(arrivals) > 1 and arrivals[-1] - arrivals[0] > 3.0, 30,
                       "3 s of re-sent first states")
    late = np.diff([t for t in arrivals if t > arrivals[0] + 1.5])  # the loop idles by now
    assert LOCKSTEP_TICK_S * 0.9 < np.median(late) < 2.5 * LOCKSTEP_TICK_S, np.median(late)

    assert refused(ros_graph.set_parameters("/platform_sim", {
        "loop.handshake_interval_s": LOCKSTEP_TICK_S / 2}), "handshake_interval_s", "out of range")


def test_an_integer_is_taken_wherever_a_double_is_declared(ros_graph):
    """``-p pk1v:=2000``, ``pk1v: 2000`` in a parameter file, ``ros2 param set /pdf_controller
    pk1v 2000`` (an INTEGER through the set service) and a Foxglove client's JSON number: each
    the same double, in effect (read back as a double), where rclpy alone refuses the type."""
    by_file = ros_graph.start_controller("pdf", pk1v=2000, pk2v=-150)  # YAML integers
    values = ros_graph.parameters("/pdf_controller")
    assert (values["pk1v"], values["pk2v"]) == (2000.0, -150.0)
    assert type(values["pk1v"]) is float and type(values["pk2v"]) is float
    ok = ros_graph.set_parameters("/pdf_controller", {"pk1v": 2500, "stale_state_timeout_s": 3})
    assert all(r.successful for r in ok), [r.reason for r in ok]
    assert get(ros_graph, "/pdf_controller", "pk1v") == 2500.0  # double_value: a double
    assert get(ros_graph, "/pdf_controller", "stale_state_timeout_s") == 3.0
    assert refused(ros_graph.set_parameters("/pdf_controller", {"pk2v": 500}),
                   "pk2v: PDF linear closed loop is unstable")  # the integer, checked as 500.0
    assert refused(ros_graph.set_parameters("/pdf_controller", {"pk1v": "2000"}), "type")
    assert by_file.stop() == 0

    plant = ros_graph.start("platform_sim", "platform_sim", "plant", arguments=[
        "--ros-args", "-p", "fidelity:=analytical", "-p", "drive.force_limit_n:=120",
        "-p", "disturbances.base_sine_frequencies_hz:=[40, 60]",
        "-p", "disturbances.base_sine_amplitudes_m_s2:=[0, 0]"])
    values = ros_graph.parameters("/platform_sim")
    assert values["drive.force_limit_n"] == 120.0 and type(values["drive.force_limit_n"]) is float
    assert values["disturbances.base_sine_frequencies_hz"] == [40.0, 60.0]
    ok = ros_graph.set_parameters("/platform_sim", {"drive.force_limit_n": 10,
                                                    "disturbances.base_sine_frequencies_hz":
                                                        [30, 70]}, atomically=True)
    assert all(r.successful for r in ok), [r.reason for r in ok]
    assert get(ros_graph, "/platform_sim", "drive.force_limit_n") == 10.0
    assert plant.stop() == 0

    # Foxglove: the bridge sets a JSON number as the parameter's current type.
    from experiment_runner.foxglove_bridge import _typed_parameter
    assert _typed_parameter("pk1v", 1600.0, 2000).type_ == Parameter.Type.DOUBLE


STARTUP_REFUSALS = {
    "unstable design": ("pdf", {"pk2v": 500.0},
                        "pdf_controller: invalid configuration: pk2v: PDF linear closed loop "
                        "is unstable"),
    "unstable design, integer": ("pdf", {"pk2v": 500}, "invalid configuration: pk2v: PDF "
                                                       "linear closed loop is unstable"),
    "smc design": ("smc", {"sliding_pole_travel": 5.0},
                   "smc_controller: invalid configuration: sliding_pole_travel: SMC design "
                   "fails its checks"),
    "out of range": ("pdf", {"pk1v": -5.0}, "invalid configuration: pk1v: "),
    "wrong type": ("pdf", {"pk1v": "abc"}, "invalid configuration: pk1v: 'abc' (string) is "
                                           "of the wrong type; expected double"),
    "node parameter": ("pdf", {"following_error_limit_m": "far"},
                       "invalid configuration: following_error_limit_m: "),
}


@pytest.mark.parametrize("case", STARTUP_REFUSALS)
def test_a_refusal_at_start_up_names_the_parameter_in_one_line(ros_graph, case):
    controller, parameters, expected = STARTUP_REFUSALS[case]
    process = ros_graph.start_controller(controller, **parameters)
    assert process.popen.wait(60) == 2
    lines = process.log_path.read_text().strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines
