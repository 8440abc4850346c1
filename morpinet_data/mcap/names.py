"""Topic names and encodings of the project's MCAP files, in one place (DESIGN style rule 5)."""

from __future__ import annotations

__all__ = [
    "CDR_ENCODING",
    "IMU_TOPIC_PREFIX",
    "MESSAGE_ENCODING",
    "ROS2MSG_ENCODING",
    "SCHEMA_ENCODING",
    "TOPIC_RTK_FIX",
    "TOPIC_RTK_NED",
    "TOPIC_RTK_POSE",
    "TOPIC_RTK_STATUS",
    "TOPIC_TF",
    "imu_topic",
]

IMU_TOPIC_PREFIX = "/imu/"
TOPIC_RTK_FIX = "/rtk/fix"
TOPIC_RTK_STATUS = "/rtk/status"
TOPIC_RTK_NED = "/rtk/ned"
TOPIC_RTK_POSE = "/rtk/pose"
TOPIC_TF = "/tf"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
CDR_ENCODING = "cdr"  # ROS 2 messages (flat ones: morpinet_data.mcap.cdr), schema encoding ros2msg
ROS2MSG_ENCODING = "ros2msg"


def imu_topic(imu_id: str) -> str:
    """Topic of one IMU's channel, e.g. ``/imu/4``."""
    return f"{IMU_TOPIC_PREFIX}{imu_id}"
