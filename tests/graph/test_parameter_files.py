"""Parameters as ROS users handle them, through the nodes' real parameter services.

Every parameter of every node has a value, so ``ros2 param dump`` is complete; the dump, as
``ros2 param dump`` writes it, loads back with ``--params-file`` and takes effect.
"""
import pytest
import yaml

pytestmark = pytest.mark.graph

# node, how to start it, a parameter to change in the dump to prove the file takes effect
NODES = {
    "/platform_sim": (("platform_sim", "platform_sim", "plant"), ("drive", "force_limit_n"),
                      123.5),
    "/smc_controller": (("smc", "servo_controller", "smc"), ("k1",), 33.0),
    "/pdf_controller": (("pdf", "servo_controller", "pdf"), ("pk1v",), 1500.0),
    "/reference": (("reference", "experiment_runner", "reference"), ("amplitude_m",), 0.02),
}


@pytest.mark.parametrize("node", NODES)
def test_a_dump_is_complete_and_loads_back_with_params_file(ros_graph, node):
    start, changed_path, changed_value = NODES[node]
    first = ros_graph.start(*start)
    before = ros_graph.parameters(node)  # raises if any parameter has no value
    assert {".".join(changed_path), "use_sim_time"} <= set(before)
    dump = yaml.safe_load(ros_graph.dump_parameters(node))
    where = dump[node.lstrip("/")]["ros__parameters"]
    for group in changed_path[:-1]:
        where = where[group]
    assert where[changed_path[-1]] != changed_value
    where[changed_path[-1]] = changed_value
    first.stop()
    params_file = ros_graph.work_dir / f"{node.lstrip('/')}.dump.yaml"
    params_file.write_text(yaml.dump(dump, default_flow_style=False))
    ros_graph.start(*start, params_file=params_file)
    after = ros_graph.parameters(node)
    expected = dict(before, **{".".join(changed_path): changed_value})
    assert after == expected
