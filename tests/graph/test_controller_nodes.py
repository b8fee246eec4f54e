"""Each controller node, alone against scripted states, publishes exactly what its pure law
computes for the same inputs, with the state's stamp; a gain change on the running node takes
effect between two periods."""
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState

from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement
from servo_controller.registry import CONTROLLERS

pytestmark = pytest.mark.graph

PERIOD_S = 1e-3


def scripted_states(count: int) -> list[PlatformMeasurement]:
    rng = np.random.default_rng(7)
    n = len(contract.STATE_JOINTS)
    return [PlatformMeasurement(k * 1_000_000, rng.normal(0, 1e-4, n), rng.normal(0, 1e-3, n),
                                rng.normal(0, 1.0, 2)) for k in range(count)]


@pytest.mark.parametrize("controller,gain,new_value", [("pdf", "pk1v", 2400.0),
                                                       ("smc", "k1", 60.0)])
def test_node_publishes_what_the_law_computes(ros_graph, controller, gain, new_value):
    spec = CONTROLLERS[controller]
    reference = sample(TrajectorySpec(profile="cyclic", cycle_period_s=0.1, cycles=1,
                                      start_s=0.0, settle_s=0.0), PERIOD_S)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.publish_trajectory(reference)
    ros_graph.start_controller(controller, following_error_limit_m=0.0)  # random states
    ros_graph.wait_for(lambda: states.get_subscription_count() >= 1, 30, "the controller")
    script = scripted_states(40)

    def answered(k: int) -> bool:
        return any(messages.decode_command(c)[0] == script[k].time_ns for c in commands)

    # Step 0 is re-sent until answered, as the plant does (the reference may still be on its
    # way); the node answers a repeat with the same command.
    deadline = time.monotonic() + 30
    while not answered(0):
        assert time.monotonic() < deadline, "no answer to the first state"
        states.publish(messages.encode_state(script[0]))
        time.sleep(0.1)
    for k in range(1, 20):
        states.publish(messages.encode_state(script[k]))
        ros_graph.wait_for(lambda k=k: answered(k), 10, f"command {k}")
    client = ros_graph.probe.create_client(SetParameters, f"/{spec.node_name}/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(
        name=gain, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                        double_value=new_value))]))
    ros_graph.wait_for(future.done, 10, "the parameter change")
    assert future.result().results[0].successful
    for k in range(20, 40):
        states.publish(messages.encode_state(script[k]))
        ros_graph.wait_for(lambda k=k: answered(k), 10, f"command {k}")

    law = spec.build(spec.params_cls(), PERIOD_S)
    expected = []
    for k, m in enumerate(script):
        if k == 20:
            law.set_parameters(spec.params_cls(**{gain: new_value}))
        expected.append(law.compute(m, reference.sample(m.time_ns)))
    published: dict[int, np.ndarray] = {}
    for stamp, forces in map(messages.decode_command, commands):
        assert np.array_equal(published.setdefault(stamp, forces), forces)  # repeats identical
    assert sorted(published) == [m.time_ns for m in script]
    assert np.array_equal(np.array([published[m.time_ns] for m in script]), np.array(expected))


def test_stale_state_is_reported_once_the_loop_ran_not_while_it_starts(ros_graph):
    """A state before the reference, then silence: still starting, no alarm. Answered states,
    then silence: the plant stopped, ERROR; a new state clears it."""
    timeout_s = 0.3
    diagnostics = ros_graph.subscribe(contract.DIAGNOSTICS_TOPIC, DiagnosticArray)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.start_controller("pdf", stale_state_timeout_s=timeout_s)
    ros_graph.wait_for(lambda: states.get_subscription_count() >= 1, 30, "the controller")
    script = scripted_states(3)

    def stale() -> bool:
        return any(s.level == DiagnosticStatus.ERROR and "stale" in s.message
                   for d in diagnostics for s in d.status)

    states.publish(messages.encode_state(script[0]))  # no reference yet: not answered
    time.sleep(10 * timeout_s)
    assert not stale() and not commands
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="cyclic", cycle_period_s=0.1,
                                                       cycles=1, start_s=0.0, settle_s=0.0),
                                        PERIOD_S))
    deadline = time.monotonic() + 30
    while not commands:
        assert time.monotonic() < deadline, "no answer to the first state"
        states.publish(messages.encode_state(script[0]))
        time.sleep(0.05)
    ros_graph.wait_for(stale, 10 + 10 * timeout_s, "the stale-state ERROR")
    errors = len(diagnostics)
    states.publish(messages.encode_state(script[1]))
    ros_graph.wait_for(lambda: any(s.level != DiagnosticStatus.ERROR for d in
                                   diagnostics[errors:] for s in d.status), 10, "the recovery")


def test_states_of_a_plant_of_the_users_own_are_read_by_joint_name(ros_graph):
    """A plant that publishes ordinary JointStates (another frame, its own joint order, only
    the four measured joints, no efforts) is answered as if it had published ours."""
    spec = CONTROLLERS["pdf"]
    reference = sample(TrajectorySpec(profile="cyclic", cycle_period_s=0.1, cycles=1,
                                      start_s=0.0, settle_s=0.0), PERIOD_S)
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    ros_graph.publish_trajectory(reference)
    ros_graph.start_controller("pdf", following_error_limit_m=0.0)
    ros_graph.wait_for(lambda: states.get_subscription_count() >= 1, 30, "the controller")
    measured = [contract.SCALE_2, contract.YAW, contract.SCALE_1, contract.Y]
    script = []
    for m in scripted_states(10):
        position, velocity = np.zeros_like(m.position), np.zeros_like(m.velocity)
        position[measured], velocity[measured] = m.position[measured], m.velocity[measured]
        script.append(PlatformMeasurement(m.time_ns, position, velocity, np.zeros(2)))

    def users_state(m: PlatformMeasurement) -> JointState:
        msg = JointState(name=[contract.STATE_JOINTS[i] for i in measured],
                         position=m.position[measured].tolist(),
                         velocity=m.velocity[measured].tolist())
        msg.header.stamp, msg.header.frame_id = messages.to_stamp(m.time_ns), "world"
        return msg

    def answered(k: int) -> bool:
        return any(messages.decode_command(c)[0] == script[k].time_ns for c in commands)

    deadline = time.monotonic() + 30
    while not answered(0):
        assert time.monotonic() < deadline, "no answer to the first state"
        states.publish(users_state(script[0]))
        time.sleep(0.1)
    for k in range(1, len(script)):
        states.publish(users_state(script[k]))
        ros_graph.wait_for(lambda k=k: answered(k), 10, f"command {k}")
    law = spec.build(spec.params_cls(), PERIOD_S)
    expected = [law.compute(m, reference.sample(m.time_ns)) for m in script]
    published = dict(map(messages.decode_command, commands))
    assert np.array_equal(np.array([published[m.time_ns] for m in script]), np.array(expected))
