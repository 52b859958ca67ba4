"""Reading a ROS 2 bag (MCAP or sqlite3 storage) into rowguard frames.

One frame per object-list message (`TrackedObjects` or `PredictedObjects`), at its header
stamp; the ego from the `Odometry` message nearest that stamp (within `max_ego_gap_s`, or
the frame is skipped and counted); with a point cloud asked for, the nearest
`PointCloud2` within the same gap replaces the object list. Frame times are seconds since
the first frame's stamp: the session's epoch.
"""
from __future__ import annotations

import bisect
import pathlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterator

from rosbags.rosbag2 import Reader

from . import mapping
from .config import JunctionFile
from .mapping import MappingError
from .messages import OBJECT_LISTS, ODOMETRY, POINT_CLOUD, typestore
from rowguard_client.types import Frame


class BagError(ValueError):
    """A bag the tool cannot read frames from: names the bag, the topic and why."""


@dataclass(frozen=True)
class BagFrame:
    """One frame with where it came from."""
    stamp_ns: int
    frame: Frame
    # The whole UUID of each track id the frame carries (the track id is its first half).
    uuids: dict[int, str]


@dataclass
class BagFrames:
    """The frames of a bag, and what was read to make them."""
    frames: list[BagFrame]
    epoch_ns: int
    objects_topic: str
    objects_type: str
    odometry_topic: str
    pointcloud_topic: str | None
    skipped: Counter[str] = field(default_factory=Counter)


def pick(connections: list[Any], wanted: str | None, types: tuple[str, ...], what: str,
         path: pathlib.Path) -> tuple[str, str]:
    """The topic to read for `what`: the one named, or the only one of `types`."""
    topics = {c.topic: c.msgtype for c in connections}
    if wanted is not None:
        if wanted not in topics:
            raise BagError(f"{path}: no topic {wanted} (it has {', '.join(sorted(topics))})")
        if topics[wanted] not in types:
            raise BagError(f"{path}: {wanted} is {topics[wanted]}, not {' or '.join(types)}")
        return wanted, topics[wanted]
    found = sorted(t for t, m in topics.items() if m in types)
    if len(found) != 1:
        have = ", ".join(found) if found else "none"
        raise BagError(f"{path}: {what}: {len(found)} topics of type {' or '.join(types)} "
                       f"({have}); name one in the junction file's topics")
    return found[0], topics[found[0]]


def messages(reader: Reader, topic: str) -> Iterator[tuple[Any, str]]:
    """The decoded messages of `topic`, each with where it is in the bag (for errors)."""
    store = typestore()
    conns = [c for c in reader.connections if c.topic == topic]
    for conn, t, raw in reader.messages(connections=conns):
        where = f"{topic} at {t} ns"
        try:
            yield store.deserialize_cdr(raw, conn.msgtype), where
        except Exception as e:  # rosbags raises several kinds for a corrupt message
            raise BagError(f"{where}: not a valid {conn.msgtype}: {e}") from None


def nearest(stamps: list[int], t: int) -> int | None:
    """Index of the stamp nearest `t` in the sorted `stamps` (None if there is none)."""
    i = bisect.bisect_left(stamps, t)
    near = [j for j in (i - 1, i) if 0 <= j < len(stamps)]
    return min(near, key=lambda j: abs(stamps[j] - t)) if near else None


def read_frames(path: pathlib.Path, junction: JunctionFile,
                use_pointcloud: bool = False) -> BagFrames:
    """The frames of the bag at `path` (its folder, or an MCAP/sqlite3 file in it)."""
    folder = path.parent if path.is_file() else path
    try:
        reader = Reader(folder)
        reader.open()
    except Exception as e:
        raise BagError(f"{folder}: not a readable ROS 2 bag: {e}") from None
    try:
        return frames_of(reader, folder, junction, use_pointcloud)
    finally:
        reader.close()


def frames_of(reader: Reader, path: pathlib.Path, junction: JunctionFile,
              use_pointcloud: bool) -> BagFrames:
    """[`read_frames`] on an open reader."""
    topics = junction.topics
    objects_topic, objects_type = pick(reader.connections, topics.objects, OBJECT_LISTS,
                                       "the object list", path)
    odometry_topic, _ = pick(reader.connections, topics.odometry, (ODOMETRY,), "the ego", path)
    cloud_topic = None
    if use_pointcloud:
        cloud_topic, _ = pick(reader.connections, topics.pointcloud, (POINT_CLOUD,),
                              "the point cloud", path)
    gap_ns = int(junction.max_ego_gap_s * 1e9)
    egos, ego_frame = [], set()
    for m, where in messages(reader, odometry_topic):
        egos.append((mapping.stamp_ns(m.header), mapping.ego_state(m, where)))
        ego_frame.add(m.header.frame_id)
    egos.sort(key=lambda e: e[0])
    ego_stamps = [s for s, _ in egos]
    clouds: list[tuple[int, Any, str]] = []
    if cloud_topic is not None:
        clouds = sorted(((mapping.stamp_ns(m.header), m, w)
                         for m, w in messages(reader, cloud_topic)), key=lambda c: c[0])
    cloud_stamps = [s for s, _, _ in clouds]
    out = BagFrames([], 0, objects_topic, objects_type, odometry_topic, cloud_topic)
    last: int | None = None
    for m, where in messages(reader, objects_topic):
        t = mapping.stamp_ns(m.header)
        if m.header.frame_id and ego_frame and m.header.frame_id not in ego_frame:
            raise BagError(f"{where}: objects in frame {m.header.frame_id!r}, odometry in "
                           f"{sorted(ego_frame)}: both must be in the map frame")
        i = nearest(ego_stamps, t)
        if i is None or abs(ego_stamps[i] - t) > gap_ns:
            out.skipped["no odometry within max_ego_gap_s"] += 1
            continue
        if last is not None and t <= last:
            out.skipped["stamp not after the previous frame's"] += 1
            continue
        lidar = None
        if cloud_topic is not None:
            j = nearest(cloud_stamps, t)
            if j is None or abs(cloud_stamps[j] - t) > gap_ns:
                out.skipped["no point cloud within max_ego_gap_s"] += 1
                continue
            lidar = mapping.lidar_batch(clouds[j][1], clouds[j][2])
        if last is None:
            out.epoch_ns = t
        last = t
        objects = [mapping.tracked_object(o, where) for o in m.objects]
        uuids = {o["id"]: mapping.uuid_hex(src.object_id) for o, src in zip(objects, m.objects)}
        frame = mapping.frame((t - out.epoch_ns) / 1e9, egos[i][1], objects, lidar)
        out.frames.append(BagFrame(t, frame, uuids))
    if not out.frames:
        raise BagError(f"{path}: no frame could be made from {objects_topic} "
                       f"(skipped: {dict(out.skipped) or 'none; the topic is empty'})")
    return out


__all__ = ["BagError", "BagFrame", "BagFrames", "MappingError", "read_frames"]
