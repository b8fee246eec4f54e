"""The DDS settings of the graph's processes (no rclpy): a faster participant discovery.

Fast DDS (rmw_fastrtps_cpp, Jazzy's default) announces a new participant 5 times in 0.5 s,
then every 3 s, and a participant that starts later hears of an earlier one only at that one's
next announcement: a controller that came up 1 s after the runner waited up to 3 s more for it
(the start-ups of about 2 s and about 4.5 s, in two groups). ``fastdds_discovery.xml``
announces every 50 ms in the first second and every 250 ms after. It is applied to our
executables (platform_sim.executables, before rclpy is imported), to every process the runner
and the test harness start (processes.graph_environment) and to their own participants, as
Fast DDS's default participant profile; never over a profile of your own: with
FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE naming a file, or another RMW,
nothing is changed. (Empty, Fast DDS would print an XML error on stdout; it gets ours.)
"""
import os
from collections.abc import MutableMapping
from pathlib import Path

DISCOVERY_PROFILE = Path(__file__).with_name("fastdds_discovery.xml")
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_discovery_profile(env: MutableMapping[str, str] = os.environ) -> MutableMapping[str, str]:
    """``env`` with our discovery profile as Fast DDS's default, unless it names its own or
    another RMW; set it in a process before its first DDS participant (rclpy.init)."""
    if (env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp").startswith("rmw_fastrtps")
            and not any(env.get(v) for v in PROFILE_VARIABLES)):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(DISCOVERY_PROFILE)
    return env
