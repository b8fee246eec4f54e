"""Checks a strict reader makes of a bag: log time never decreasing in file order.

`log_time_decreases` reads every MCAP file of a bag in file order, as `ros2 bag play` and
streaming readers do, with the mcap library alone, and lists each place where a message's log
time is before the latest one already read (across topics and across split files).
"""
from pathlib import Path

from mcap.reader import make_reader

from experiment_runner.bag.reader import bag_files


def log_time_decreases(folder: Path | str, limit: int = 10) -> list[str]:
    """Where log time runs backwards in file order (at most ``limit`` places), [] if nowhere."""
    found: list[str] = []
    latest, latest_topic = -(2**63), ""
    for path in bag_files(folder):
        with open(path, "rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                if message.log_time < latest:
                    found.append(f"{path.name}: {channel.topic} at {message.log_time} ns after "
                                 f"{latest_topic} at {latest} ns")
                    if len(found) >= limit:
                        return found
                else:
                    latest, latest_topic = message.log_time, channel.topic
    return found
