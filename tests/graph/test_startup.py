"""The start-up's settings and its report (no timings here: those are benchmarks/startup.py's).
"""
import xml.etree.ElementTree as ET

from experiment_runner.graph import StartUp
from experiment_runner.processes import graph_environment
from platform_sim.dds import DISCOVERY_PROFILE, use_discovery_profile

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_discovery_profile_is_fast_dds_default_and_never_over_a_users_own():
    participant = ET.parse(DISCOVERY_PROFILE).getroot().find("f:profiles/f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    config = participant.find("f:rtps/f:builtin/f:discovery_config", NS)
    assert config.find("f:leaseAnnouncement/f:nanosec", NS).text == "250000000"
    assert config.find("f:initialAnnouncements/f:count", NS).text == "20"
    assert use_discovery_profile({})["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(DISCOVERY_PROFILE)
    for own in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"},
                {"FASTDDS_DEFAULT_PROFILES_FILE": "/mine.xml"},
                {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        assert use_discovery_profile(dict(own)) == own
    env = graph_environment(7, base={})
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(DISCOVERY_PROFILE)
    mine = graph_environment(7, base={"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"


def test_the_start_up_line_reads_back_as_its_parts():
    startup = StartUp()
    base = startup.marks["imports"]
    for i, part in enumerate(StartUp.PARTS[1:], 1):
        startup.mark(part, base + 0.25 * i)
    seconds = startup.seconds()
    assert [seconds[p] for p in StartUp.PARTS[1:]] == [0.25, 0.25, 0.25]
    found = StartUp.LINE.search(f"[run] {startup.line()}")
    read = dict(zip(("process_s", *StartUp.PARTS), map(float, found.groups()), strict=True))
    assert read == {k: round(v, 2) for k, v in seconds.items()}
