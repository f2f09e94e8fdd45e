"""Decodes the edge's ROS 2 outputs, as captured off zenoh during a live
flight, with `rosbags` (the real message definitions of its ROS 2 Jazzy type
store), and checks that they say something sensible.

Usage: python ros2_outputs.py KEY=TYPE=FILE ...
Exits 0 when every output decodes and passes; prints what failed otherwise.
"""

import math
import sys

from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_JAZZY)
failures = []
seen = {}


def finite(*values):
    return all(math.isfinite(v) for v in values)


def check_pose(key, pose):
    p, q = pose.position, pose.orientation
    norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
    if not finite(p.x, p.y, p.z) or abs(norm - 1.0) > 1e-6:
        failures.append(f"{key}: pose {p} {q}")


for arg in sys.argv[1:]:
    key, msgtype, path = arg.split("=", 2)
    with open(path, "rb") as f:
        raw = f.read()
    try:
        msg = ts.deserialize_cdr(raw, msgtype)
    except Exception as e:  # noqa: BLE001 - report any decoder refusal
        failures.append(f"{key}: {msgtype} does not decode: {e}")
        continue
    seen[key] = msgtype
    if msgtype == "geometry_msgs/msg/PoseStamped":
        if msg.header.frame_id != "odom":
            failures.append(f"{key}: frame {msg.header.frame_id!r}")
        check_pose(key, msg.pose)
    elif msgtype == "nav_msgs/msg/Path":
        if len(msg.poses) < 2:
            failures.append(f"{key}: {len(msg.poses)} poses")
        for p in msg.poses:
            check_pose(key, p.pose)
    elif msgtype == "visualization_msgs/msg/MarkerArray":
        if not msg.markers or any(m.ns != "fly0" for m in msg.markers):
            failures.append(f"{key}: markers {[m.ns for m in msg.markers]}")
        for m in msg.markers:
            check_pose(key, m.pose)
            if m.type == 9 and not m.text:
                failures.append(f"{key}: empty text marker")
    else:
        failures.append(f"{key}: unexpected type {msgtype}")

if failures:
    print("\n".join(failures))
    sys.exit(1)
print(f"ros2 outputs: {len(seen)} decoded with rosbags: {sorted(seen)}")
