"""Play ROS 2 bags through a rowguard server, with no ROS installation.

- `read_frames(bag, junction)` reads a bag (MCAP or sqlite3 storage) with Autoware
  `TrackedObjects` or `PredictedObjects`, `nav_msgs/Odometry` for the ego and optionally
  `sensor_msgs/PointCloud2`, and maps them to rowguard frames (`mapping`, docs/ROS2.md).
- `play(client, frames, request)` drives a session over gRPC; `write_csv` and `write_mcap`
  keep what it answered.
- `write_bag(path, frames, junction)` writes a synthetic bag from a rowguard recording.

The Autoware message definitions are shipped in `msgs/` (Apache-2.0, `msgs/NOTICE.md`).
"""
from __future__ import annotations

from .bag import BagError, BagFrame, BagFrames, read_frames
from .config import ConfigError, JunctionFile, Topics, load, parse
from .mapping import MappingError
from .play import Played, play, write_csv, write_mcap
from .synth import bag_view, write_bag

__version__ = "1.0.0"

__all__ = ["BagError", "BagFrame", "BagFrames", "read_frames", "ConfigError", "JunctionFile",
           "Topics", "load", "parse", "MappingError", "Played", "play", "write_csv",
           "write_mcap", "bag_view", "write_bag"]
