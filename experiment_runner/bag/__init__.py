"""rosbag2 (Jazzy) MCAP bags in pure Python: write raw CDR, read as arrays, repair killed bags.

Nothing here imports rclpy: the writer takes exact CDR payloads, the reader decodes with
mcap_ros2 using the ros2msg schemas stored in the bag.
"""
from experiment_runner.bag.reader import (
    BagMessage,
    DiagnosticEntry,
    ReferenceTrajectory,
    RunRecord,
    bag_info,
    iter_messages,
    load_run,
)
from experiment_runner.bag.repair import RepairReport, repair_bag
from experiment_runner.bag.schemas import message_definition, type_description_hash
from experiment_runner.bag.writer import BagWriter, qos_profile

__all__ = [
    "BagMessage",
    "BagWriter",
    "DiagnosticEntry",
    "ReferenceTrajectory",
    "RepairReport",
    "RunRecord",
    "bag_info",
    "iter_messages",
    "load_run",
    "message_definition",
    "qos_profile",
    "repair_bag",
    "type_description_hash",
]
