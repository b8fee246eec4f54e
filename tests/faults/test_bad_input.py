"""Bad input on every topic a node subscribes to: rejected, counted and reported on
/diagnostics, never integrated or passed on."""
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from experiment_runner.testing import latest_status
from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement

pytestmark = pytest.mark.graph


def joint_state(stamp_ns: int, names, effort=(), position=(), velocity=()) -> JointState:
    msg = JointState(name=list(names), effort=list(effort), position=list(position),
                     velocity=list(velocity))
    msg.header.stamp = messages.to_stamp(stamp_ns)
    msg.header.frame_id = contract.STATE_FRAME
    return msg


def test_plant_rejects_bad_commands_and_integrates_only_good_ones(ros_graph):
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    # depth 100: a burst of 20 must not overwrite itself in the publisher's own history
    commands = ros_graph.publisher(contract.COMMAND_TOPIC, JointState,
                                   QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    ros_graph.start_plant(fidelity="analytical")
    ros_graph.wait_for(lambda: commands.get_subscription_count() >= 1 and states, 30,
                       "the plant")
    motors = contract.MOTOR_JOINTS
    bad = [joint_state(0, motors, [float("nan"), 1.0]),  # NaN
           joint_state(0, motors, [1.0, float("inf")]),  # Inf
           joint_state(0, motors, [1.0, 2.0, 3.0]),  # wrong length
           joint_state(0, ("left", "right"), [1.0, 2.0]),  # wrong joint names
           joint_state(5_000_000, motors, [1.0, 2.0])]  # a future step
    for msg in bad:
        commands.publish(msg)
    ros_graph.wait_for(lambda: latest_status(diagnostics, "platform_sim").get(
        "malformed_command") == "4" and latest_status(diagnostics, "platform_sim").get(
        "future_stamp") == "1", 30, "the plant to count the bad commands")
    assert {messages.decode_state(s).time_ns for s in states} == {0}  # nothing integrated
    commands.publish(messages.encode_command(0, np.array([1.0, 1.0])))
    ros_graph.wait_for(lambda: any(messages.decode_state(s).time_ns == 1_000_000
                                   for s in states), 30, "step 1")
    # Step 1, not step 0: answers to the re-sent copies of step 0 are expected, not rejected.
    good = messages.encode_command(1_000_000, np.array([1.0, 1.0]))
    for _ in range(20):  # a burst of the same command: applied once
        commands.publish(good)
    ros_graph.wait_for(lambda: any(messages.decode_state(s).time_ns == 2_000_000
                                   for s in states), 30, "step 2")
    # Both ends keep 1000 samples (contract.PER_STEP_HISTORY_DEPTH): the whole burst arrives,
    # is applied once, and the other 19 are counted as repeats.
    ros_graph.wait_for(lambda: latest_status(diagnostics, "platform_sim").get(
        "duplicate_stamp") == "19", 30, "the repeats to be counted")
    values = latest_status(diagnostics, "platform_sim")
    assert values["applied_commands"] == "2" and values["step"] == "2"
    assert values["_level"] == 1  # WARN: rejected input, still running


def test_controller_rejects_bad_states_and_publishes_nothing_for_them(ros_graph):
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=1), 1e-3))
    ros_graph.start_controller("pdf")
    ros_graph.wait_for(lambda: states.get_subscription_count() >= 1
                       and "reference" not in latest_status(diagnostics, "pdf").get(
                           "_message", "waiting for the reference"), 30, "the controller")
    n = len(contract.STATE_JOINTS)
    good = [0.0] * n
    for msg in [joint_state(0, contract.STATE_JOINTS, good, [float("nan")] * n, good),
                joint_state(0, contract.STATE_JOINTS[:-1], good[:-1], good[:-1], good[:-1]),
                joint_state(0, ["a"] * n, good, good, good)]:
        states.publish(msg)
    ros_graph.wait_for(lambda: latest_status(diagnostics, "pdf").get("malformed_state") == "3",
                       30, "three rejected states")
    m = PlatformMeasurement(5_000_000, np.zeros(n), np.zeros(n), np.zeros(2))
    states.publish(messages.encode_state(m))
    ros_graph.wait_for(lambda: len(commands) == 1, 30, "the answer to a good state")
    states.publish(messages.encode_state(PlatformMeasurement(3_000_000, np.zeros(n),
                                                             np.zeros(n), np.zeros(2))))
    ros_graph.wait_for(lambda: latest_status(diagnostics, "pdf").get("out_of_order_state")
                       == "1", 30, "the out-of-order state to be counted")
    assert [messages.decode_command(c)[0] for c in commands] == [5_000_000]


def rejections(values: dict) -> dict:
    return {k: v for k, v in values.items() if k.endswith("_stamp") or k.endswith("_command")}


def test_drive_states_servo_off_emergency_stop_and_reset(ros_graph):
    """Like a drive: an e-stop disables the drives while time and states go on, the
    controller names it, servo on is refused until reset, and reset rejects nothing."""
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=1), 1e-3))
    ros_graph.start_plant(fidelity="analytical")
    ros_graph.start_controller("pdf")
    ros_graph.wait_for(lambda: len(states) > 50, 30, "the loop to run")

    def plant() -> dict:
        return latest_status(diagnostics, "platform_sim")

    def stamps_after(count: int, more: int) -> None:
        ros_graph.wait_for(lambda: len(states) > count + more, 30, f"{more} more states")

    assert ros_graph.call("/platform/servo_on", SetBool, SetBool.Request(data=False)).success
    stamps_after(len(states), 50)
    assert np.allclose(messages.decode_state(states[-1]).applied_force_n, 0.0, atol=1e-9)
    assert ros_graph.call("/platform/servo_on", SetBool, SetBool.Request(data=True)).success
    reply = ros_graph.call("/platform/emergency_stop", Trigger, Trigger.Request())
    assert reply.success and reply.message == "emergency stop: drives disabled"
    ros_graph.wait_for(lambda: plant().get("_message") == "emergency stop", 30,
                       "the emergency stop on /diagnostics")
    assert plant()["_level"] == 2 and plant()["drive_state"] == "emergency stop"
    stopped = len(states)
    stamps_after(stopped, 200)  # simulated time goes on during the stop
    times = [messages.decode_state(s).time_ns for s in states[stopped:]]
    assert times == sorted(times) and len(set(times)) == len(times)
    ros_graph.wait_for(lambda: "emergency stop" in latest_status(diagnostics, "pdf").get(
        "_message", ""), 30, "the controller to name the drive state")
    controller = latest_status(diagnostics, "pdf")
    assert "stale" not in controller["_message"] and controller["_level"] == 1
    refused = ros_graph.call("/platform/servo_on", SetBool, SetBool.Request(data=True))
    assert not refused.success and "emergency stop" in refused.message
    assert "reset" in refused.message
    reply = ros_graph.call("/platform/reset_alarm", Trigger, Trigger.Request())
    assert reply.success and reply.message == "cleared: emergency stop"
    stamps_after(len(states), 200)
    ros_graph.wait_for(lambda: plant().get("drive_state") == "servo on", 30, "servo on again")
    assert plant()["alarm"] == "none" and plant()["_level"] == 0
    assert plant()["_message"] == "servo on"
    assert rejections(plant()) == {}  # neither the start, the stop nor the reset rejected any
    ros_graph.wait_for(lambda: latest_status(diagnostics, "pdf").get("_message") == "running",
                       30, "the controller's diagnostic to clear")
    # Each latched condition logged when set and when cleared, in that order.
    plant_log, controller_log = (p.log_path.read_text() for p in ros_graph.processes)
    assert (plant_log.index("servo off (servo_on False)") < plant_log.index("servo on (servo_on")
            < plant_log.index("drives disabled: emergency stop")
            < plant_log.index("servo_on True refused: emergency stop is latched")
            < plant_log.index("drives enabled again, reset_alarm cleared: emergency stop")
            ), plant_log
    stop = controller_log.index("the plant reports: emergency stop")
    assert controller_log.index("the plant's drives are on again", stop) > stop, controller_log


def test_free_running_plant_keeps_time_and_trips_its_watchdog(ros_graph):
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    commands = ros_graph.publisher(contract.COMMAND_TOPIC, JointState)
    ros_graph.start_plant(**{"fidelity": "analytical", "loop.lockstep": False,
                             "loop.missed_commands_limit": 20})
    ros_graph.wait_for(lambda: len(states) > 50 and commands.get_subscription_count() >= 1,
                       30, "states without any command: the plant keeps time")
    stamps = [messages.decode_state(s).time_ns for s in states[:50]]
    assert stamps == sorted(stamps) and len(set(stamps)) == 50
    now = messages.decode_state(states[-1]).time_ns
    commands.publish(messages.encode_command(now, np.array([1.0, 1.0])))  # one, then silence
    ros_graph.wait_for(lambda: "no fresh command" in latest_status(
        diagnostics, "platform_sim").get("_message", ""), 30, "the free-running watchdog")


def test_a_rejection_warning_clears_after_a_second_of_good_input(ros_graph):
    """A rejected command (the plant's) and a rejected state (the controller's) raise WARN,
    logged; once a second of good steps has followed, each is back to OK, logged, its count
    kept in the message and in the values; a new rejection raises it again."""
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    bad_commands = ros_graph.publisher(contract.COMMAND_TOPIC, JointState)
    bad_states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=1), 1e-3))
    plant = ros_graph.start_plant(fidelity="analytical")
    controller = ros_graph.start_controller("pdf")
    ros_graph.wait_for(lambda: len(states) > 50 and bad_commands.get_subscription_count()
                       and bad_states.get_subscription_count() >= 2, 30, "the loop to run")

    def status(node: str) -> dict:
        return latest_status(diagnostics, node)

    def rejected_once(node: str, what: str) -> bool:
        return status(node).get("_level") == 1 and f"rejected {what} (1); last: " in status(
            node).get("_message", "")

    bad_commands.publish(joint_state(0, contract.MOTOR_JOINTS, [float("nan"), 1.0]))
    n = len(contract.STATE_JOINTS)
    bad_states.publish(joint_state(0, ["a"] * n, [0.0] * n, [0.0] * n, [0.0] * n))
    ros_graph.wait_for(lambda: rejected_once("platform_sim", "commands"), 30, "the plant's WARN")
    ros_graph.wait_for(lambda: rejected_once("pdf", "inputs"), 30, "the controller's WARN")
    warned_at_step = int(status("platform_sim")["step"])
    ros_graph.wait_for(lambda: status("platform_sim").get("_level") == 0, 30, "the plant's OK")
    ros_graph.wait_for(lambda: status("pdf").get("_level") == 0, 30, "the controller's OK")
    plant_ok, controller_ok = status("platform_sim"), status("pdf")
    assert plant_ok["_message"].startswith("servo on; rejected commands earlier: 1 (last: "
                                           "malformed_command: ")
    assert controller_ok["_message"].startswith("running; rejected inputs earlier: 1 (last: "
                                                "malformed_state: ")
    assert plant_ok["malformed_command"] == "1" and controller_ok["malformed_state"] == "1"
    assert int(plant_ok["step"]) > warned_at_step  # cleared by good steps, not by the clock
    for process, rejected in ((plant, "rejected a command (malformed_command"),
                              (controller, "rejected (malformed_state")):
        log = process.log_path.read_text()
        assert log.index(rejected) < log.index("good again for 1 s"), log
    bad_commands.publish(joint_state(0, contract.MOTOR_JOINTS, [1.0, float("inf")]))
    ros_graph.wait_for(lambda: "rejected commands (2); last: " in status("platform_sim").get(
        "_message", ""), 30, "the plant's WARN again")
    ros_graph.wait_for(lambda: plant.log_path.read_text().count("rejected a command") == 2, 30,
                       "the second WARN logged")
