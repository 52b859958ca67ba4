"""The ROS 2 message types the bag reader knows: the ROS 2 Humble store of `rosbags`
(std_msgs, geometry_msgs, nav_msgs, sensor_msgs, unique_identifier_msgs) plus the
Autoware perception messages shipped in `msgs/` (their licence: `msgs/NOTICE.md`)."""
from __future__ import annotations

import functools
from importlib import resources

from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.store import Typestore

AUTOWARE = "autoware_perception_msgs/msg/"
TRACKED_OBJECTS = AUTOWARE + "TrackedObjects"
PREDICTED_OBJECTS = AUTOWARE + "PredictedObjects"
OBJECT_LISTS = (TRACKED_OBJECTS, PREDICTED_OBJECTS)
ODOMETRY = "nav_msgs/msg/Odometry"
POINT_CLOUD = "sensor_msgs/msg/PointCloud2"


@functools.cache
def typestore() -> Typestore:
    """A type store that decodes and encodes every message the tool reads or writes."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    folder = resources.files("rowguard_ros2bag") / "msgs" / "autoware_perception_msgs" / "msg"
    types = {}
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".msg"):
            name = AUTOWARE + entry.name.removesuffix(".msg")
            types.update(get_types_from_msg(entry.read_text(), name))
    store.register(types)
    return store

