"""The graph across two hosts: the runner with the plant in one network namespace, the
controller in another, joined by a veth pair; one ROS domain, discovery on the subnet, DDS over
UDP only (no shared memory between the two). Lockstep over the link gives the bag of the
one-host run, byte for byte.

Needs root (network namespaces); where they cannot be made the test is skipped, saying why.
The controller is started as its user would on the second host, and the runner is told
``--controller remote``. The addresses are from 198.18.0.0/15, the block set aside for network
tests (RFC 2544), on a link that exists only inside the two namespaces.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiment_runner.bag.reader import iter_messages
from experiment_runner.processes import (
    DomainLease,
    NodeProcess,
    graph_environment,
    resolve_executable,
)
from experiment_runner.testing import payload_digests, run_experiment_runner
from platform_sim import contract

pytestmark = pytest.mark.graph

MOVE = ["--set", "plant.fidelity=analytical", "--set", "trajectory.amplitude_m=0.01",
        "--set", "trajectory.cycle_period_s=0.4", "--set", "trajectory.cycles=1",
        "--set", "trajectory.settle_s=0.1"]
UDP_ONLY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
PER_STEP = (contract.CLOCK_TOPIC, contract.STATE_TOPIC, contract.COMMAND_TOPIC)


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts():
    """Namespaces (host_a, host_b) with 198.18.0.1 and .2 on one veth link, multicast routed."""
    tag = f"servo{os.getpid() % 100000}"
    hosts = (f"{tag}_a", f"{tag}_b")
    made = []
    try:
        for host in hosts:
            ip("netns", "add", host)
            made.append(host)
        ip("link", "add", f"{tag}a", "type", "veth", "peer", "name", f"{tag}b")
        for host, end, address in zip(hosts, (f"{tag}a", f"{tag}b"), ("198.18.0.1",
                                                                        "198.18.0.2"),
                                      strict=True):
            ip("link", "set", end, "netns", host)
            ip("-n", host, "addr", "add", f"{address}/24", "dev", end)
            ip("-n", host, "link", "set", end, "up")
            ip("-n", host, "link", "set", "lo", "up")
            ip("-n", host, "route", "add", "224.0.0.0/4", "dev", end)  # DDS discovery
    except (subprocess.CalledProcessError, FileNotFoundError, PermissionError) as exc:
        for host in made:
            subprocess.run(["ip", "netns", "del", host], capture_output=True)
        detail = getattr(exc, "stderr", "") or exc
        pytest.skip(f"cannot make network namespaces here (needs root and iproute2): {detail}")
    try:
        yield hosts
    finally:
        for host in hosts:  # deleting a namespace deletes its end of the link, and the link
            subprocess.run(["ip", "netns", "del", host], capture_output=True)


def test_the_graph_split_across_two_hosts_records_the_one_host_bag(two_hosts, tmp_path):
    host_a, host_b = two_hosts
    one_host = run_experiment_runner(["--controller", "pdf", "--name", "run", *MOVE,
                                      "--output", str(tmp_path / "one"), "--quiet"])
    assert one_host.returncode == 0, one_host.stderr
    with DomainLease() as lease:  # a free domain, used by the runner once released
        domain = lease.domain_id
    env = dict(graph_environment(domain, discovery_range="SUBNET"), **UDP_ONLY)
    log = open(tmp_path / "controller.log", "wb")
    controller = NodeProcess("controller on host b", subprocess.Popen(  # as its user starts it
        ["ip", "netns", "exec", host_b, str(resolve_executable("servo_controller", "pdf")),
         "--ros-args", "-p", "period_s:=0.001"], env=env, stdout=log,
        stderr=subprocess.STDOUT, start_new_session=True), tmp_path / "controller.log", log)
    try:
        split = subprocess.run(
            ["ip", "netns", "exec", host_a, str(Path(sys.prefix) / "bin/experiment-runner"),
             "--domain", str(domain), "--discovery-range", "SUBNET", "--controller", "remote",
             "--name", "run", *MOVE, "--output", str(tmp_path / "two"), "--quiet"],
            env=env, capture_output=True, text=True, timeout=300)
    finally:
        assert controller.stop() == 0, controller.log_tail()
    assert split.returncode == 0, split.stderr
    steps = len(list(iter_messages(tmp_path / "two/bags/run", ["/servo/command"])))
    received = json.loads(subprocess.run(["ip", "-n", host_a, "-j", "-s", "link", "show"],
                                         capture_output=True, text=True, check=True).stdout)
    over_link = sum(i["stats64"]["rx"]["bytes"] for i in received if i["ifname"] != "lo")
    assert over_link > steps * 48  # every command crossed the link (48 B of CDR each)
    assert (payload_digests(tmp_path / "two/bags/run", PER_STEP)
            == payload_digests(tmp_path / "one/bags/run", PER_STEP))
