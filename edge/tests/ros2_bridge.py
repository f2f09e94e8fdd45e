"""ROS 2 messages serialised by `rosbags` (with the real message definitions
of its ROS 2 Jazzy type store), published with the PyPI zenoh client on the
keys zenoh-bridge-ros2dds uses, or those rmw_zenoh uses (domain, DDS type
name, the type's RIHS01 hash from rosbags, and an attachment as rmw_zenoh
sends one); `fly0-edge ros2-probe` reads them through the edge's own
subscribers and decoders, and its output must equal the reference decode
made here from the same messages with rosbags and numpy.

Usage: python ros2_bridge.py PROBE_EXE CONFIG PORT ros2-bridge|rmw-zenoh
Exits 0 when every check passes; prints what differs otherwise.
"""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

probe_exe, config, port, convention = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
ts = get_typestore(Stores.ROS2_JAZZY)
DOMAIN = 0


def key(topic, msgtype):
    """The zenoh key of a ROS 2 topic under the convention."""
    if convention == "ros2-bridge":
        return topic.strip("/")
    package, _, name = msgtype.split("/")
    return f"{DOMAIN}/{topic.strip('/')}/{package}::msg::dds_::{name}_/{ts.hash_rihs01(msgtype)}"


# rmw_zenoh's attachment: sequence number, source timestamp, publisher gid.
ATTACHMENT = (7).to_bytes(8, "little") + (1_700_000_000 * 10**9).to_bytes(8, "little") + bytes(range(16))
T = ts.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
Point = T["geometry_msgs/msg/Point"]
Vec3 = T["geometry_msgs/msg/Vector3"]
Quat = T["geometry_msgs/msg/Quaternion"]
Pose = T["geometry_msgs/msg/Pose"]


def header(frame, sec, nanosec):
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def cdr(msg, name, little_endian=True):
    return bytes(ts.serialize_cdr(msg, name, little_endian=little_endian))


# The drone: base_link -> camera_link -> optical frame, base_link -> lidar.
optical = Quat(x=-0.5, y=0.5, z=-0.5, w=0.5)  # optical z along body x
TS = T["geometry_msgs/msg/TransformStamped"]
Transform = T["geometry_msgs/msg/Transform"]
tf = T["tf2_msgs/msg/TFMessage"](transforms=[
    TS(header=header("base_link", 0, 0), child_frame_id="camera_link",
       transform=Transform(translation=Vec3(x=0.12, y=0.0, z=0.04), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))),
    TS(header=header("camera_link", 0, 0), child_frame_id="camera_color_optical_frame",
       transform=Transform(translation=Vec3(x=0.0, y=0.015, z=0.0), rotation=optical)),
    TS(header=header("base_link", 0, 0), child_frame_id="lidar_link",
       transform=Transform(translation=Vec3(x=0.0, y=0.0, z=0.1), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))),
])

W, H = 8, 6
rng = np.random.default_rng(7)
rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
depth_m = rng.uniform(0.3, 20.0, size=(H, W)).astype("<f4")
depth_m[0, 0] = np.nan
depth_m[1, 2] = -1.0
STAMP = (1_700_000_100, 250_000_000)
STAMP_NS = STAMP[0] * 10**9 + STAMP[1]
Image = T["sensor_msgs/msg/Image"]
# Colour as bgr8 with padded rows; depth as 32FC1 metres: both need conversion.
bgr = np.zeros((H, W * 3 + 4), dtype=np.uint8)
bgr[:, : W * 3] = rgb[:, :, ::-1].reshape(H, W * 3)
colour = Image(header=header("camera_color_optical_frame", *STAMP), height=H, width=W, encoding="bgr8",
               is_bigendian=0, step=W * 3 + 4, data=bgr.reshape(-1))
depth = Image(header=header("camera_color_optical_frame", *STAMP), height=H, width=W, encoding="32FC1",
              is_bigendian=0, step=W * 4, data=np.frombuffer(depth_m.tobytes(), dtype=np.uint8))
K = [600.5, 0.0, 4.1, 0.0, 601.5, 2.9, 0.0, 0.0, 1.0]
info = T["sensor_msgs/msg/CameraInfo"](
    header=header("camera_color_optical_frame", *STAMP), height=H, width=W, distortion_model="plumb_bob",
    d=np.zeros(5, dtype=np.float64), k=np.array(K), r=np.eye(3).flatten(),
    p=np.array([600.5, 0, 4.1, 0, 0, 601.5, 2.9, 0, 0, 0, 1, 0], dtype=np.float64), binning_x=0, binning_y=0,
    roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

# An Ouster-like cloud: 4 rings x 5 columns, x y z intensity t ring, NaN where no return.
PointField = T["sensor_msgs/msg/PointField"]
layout = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_pad", "<f4"), ("intensity", "<f4"),
                   ("t", "<u4"), ("ring", "<u2"), ("_pad2", "u1", (6,))])
points = np.zeros((4, 5), dtype=layout)
points["x"] = rng.uniform(-30, 30, size=(4, 5))
points["y"] = rng.uniform(-30, 30, size=(4, 5))
points["z"] = rng.uniform(-3, 3, size=(4, 5))
points["x"][2, 3] = np.nan
points["ring"] = np.arange(4)[:, None]
fields = [PointField(name="x", offset=0, datatype=7, count=1), PointField(name="y", offset=4, datatype=7, count=1),
          PointField(name="z", offset=8, datatype=7, count=1),
          PointField(name="intensity", offset=16, datatype=7, count=1),
          PointField(name="t", offset=20, datatype=6, count=1), PointField(name="ring", offset=24, datatype=4, count=1)]
LIDAR_STAMP = (1_700_000_100, 200_000_000)
cloud = T["sensor_msgs/msg/PointCloud2"](
    header=header("lidar_link", *LIDAR_STAMP), height=4, width=5, fields=fields, is_bigendian=False,
    point_step=layout.itemsize, row_step=layout.itemsize * 5,
    data=np.frombuffer(points.tobytes(), dtype=np.uint8), is_dense=False)

Odometry = T["nav_msgs/msg/Odometry"]
PoseWC = T["geometry_msgs/msg/PoseWithCovariance"]
TwistWC = T["geometry_msgs/msg/TwistWithCovariance"]
Twist = T["geometry_msgs/msg/Twist"]


def odometry(sec, nanosec, x):
    return Odometry(header=header("odom", sec, nanosec), child_frame_id="base_link",
                    pose=PoseWC(pose=Pose(position=Point(x=x, y=2.0, z=3.0),
                                          orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                                covariance=np.zeros(36, dtype=np.float64)),
                    twist=TwistWC(twist=Twist(linear=Vec3(x=1.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0)),
                                  covariance=np.zeros(36, dtype=np.float64)))


# Odometry at 180 ms and 260 ms of second 1_700_000_100, x = 1.8 m and 2.6 m
# (10 m/s): the frame at 250 ms is at x = 2.5, the scan at 200 ms at x = 2.0.
odometry_msgs = [odometry(1_700_000_100, 180_000_000, 1.8), odometry(1_700_000_100, 260_000_000, 2.6)]

# Reference decode, from the deserialised messages.
rgb_back = ts.deserialize_cdr(cdr(colour, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
rows = np.asarray(rgb_back.data).reshape(H, -1)[:, : W * 3].reshape(H, W, 3)[:, :, ::-1]
expect_rgb = rows.reshape(-1).tolist()
depth_back = ts.deserialize_cdr(cdr(depth, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
dm = np.frombuffer(np.asarray(depth_back.data).tobytes(), dtype="<f4")
mm = np.round(dm.astype(np.float32) * np.float32(1000.0))
expect_depth = np.where(np.isfinite(mm) & (mm >= 1) & (mm <= 65535), mm, 0).astype(np.uint16).tolist()
cloud_back = ts.deserialize_cdr(cdr(cloud, "sensor_msgs/msg/PointCloud2"), "sensor_msgs/msg/PointCloud2")
pts = np.frombuffer(np.asarray(cloud_back.data).tobytes(), dtype=layout).reshape(-1)
xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1)
expect_points = xyz[np.all(np.isfinite(xyz), axis=1)].tolist()

session = zenoh.open(zenoh.Config.from_json5(json.dumps({
    "mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
    "scouting": {"multicast": {"enabled": False}},
})))
TF, INFO, IMAGE, CLOUD, ODOM = ("tf2_msgs/msg/TFMessage", "sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/Image",
                                "sensor_msgs/msg/PointCloud2", "nav_msgs/msg/Odometry")
payloads = [
    (key("/tf_static", TF), cdr(tf, TF)),
    (key("/camera/color/camera_info", INFO), cdr(info, INFO)),
    # Bad input: a truncated cloud and an image in another frame; both refused and counted
    # (sent first: the probe stops after the four good inputs).
    (key("/lidar/points", CLOUD), cdr(cloud, CLOUD)[:-40]),
    (key("/camera/color/image_raw", IMAGE), cdr(Image(header=header("camera_link", *STAMP), height=H, width=W,
                                                      encoding="bgr8", is_bigendian=0, step=W * 3 + 4,
                                                      data=bgr.reshape(-1)), IMAGE)),
    *[(key("/odom", ODOM), cdr(o, ODOM)) for o in odometry_msgs],
    # Big-endian CDR for the depth image: the encapsulation says so.
    (key("/camera/aligned_depth_to_color/image_raw", IMAGE), cdr(depth, IMAGE, little_endian=False)),
    (key("/camera/color/image_raw", IMAGE), cdr(colour, IMAGE)),
    (key("/lidar/points", CLOUD), cdr(cloud, CLOUD)),
]

stop = threading.Event()


def put(k, payload):
    if convention == "rmw-zenoh":
        session.put(k, payload, attachment=ATTACHMENT)
    else:
        session.put(k, payload)


def publish():
    # Repeat the mounts until the probe has them (a late joiner), then send the rest once.
    while not stop.is_set() and not started.is_set():
        put(*payloads[0])
        time.sleep(0.1)
    time.sleep(1.0)  # the probe declares its sensor subscribers after the mounts
    for k, payload in payloads[1:]:
        put(k, payload)
        time.sleep(0.05)


started = threading.Event()
probe = subprocess.Popen([probe_exe, "ros2-probe", "--config", config, "--zenoh-connect", f"tcp/127.0.0.1:{port}",
                          "--count", "4", "--timeout-s", "15", "--data"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
publisher = threading.Thread(target=publish)
publisher.start()
lines = []
for line in probe.stdout:
    lines.append(json.loads(line))
    if "mounts" in lines[-1]:
        started.set()
probe.wait(timeout=30)
stop.set()
started.set()
publisher.join()
stderr = probe.stderr.read()
session.close()

failures = []


def check(what, ok, detail=""):
    if not ok:
        failures.append(f"{what}: {detail}")


by_kind = {}
for line in lines:
    (kind, value), = line.items()
    by_kind.setdefault(kind, []).append(value)
check("probe exit", probe.returncode == 0, f"{probe.returncode}: {stderr[-2000:]}")
mounts = by_kind.get("mounts", [{}])[0]
cam = mounts.get("camera", {})
check("camera mount", np.allclose(cam.get("translation", [0] * 3), [0.12, 0.015, 0.04]), cam)
check("camera rotation", np.allclose(np.abs(cam.get("rotation_xyzw", [0] * 4)), [0.5] * 4), cam)
lidar_mount = mounts.get("lidar", {})
check("lidar mount", np.allclose(lidar_mount.get("translation", [0] * 3), [0.0, 0.0, 0.1]), lidar_mount)
odo = by_kind.get("odometry", [])
check("odometry", [o["world_from_body"]["translation"] for o in odo] == [[1.8, 2.0, 3.0], [2.6, 2.0, 3.0]], odo)
frames = by_kind.get("camera", [])
check("one frame", len(frames) == 1, len(frames))
if frames:
    f = frames[0]
    check("frame stamp", f["stamp_nanos"] == STAMP_NS, f["stamp_nanos"])
    check("frame size", (f["width"], f["height"]) == (W, H), (f["width"], f["height"]))
    check("intrinsics", f["k"] == [600.5, 601.5, 4.1, 2.9], f["k"])
    check("rgb", f["rgb"] == expect_rgb, "pixels differ")
    # Rounding of exact halves may differ by one millimetre (numpy rounds half to even).
    d = np.abs(np.array(f["depth_mm"], dtype=np.int64) - np.array(expect_depth, dtype=np.int64))
    check("depth", len(f["depth_mm"]) == len(expect_depth) and d.max() <= 1, f"{f['depth_mm'][:6]} vs {expect_depth[:6]}")
    check("no-depth pixels", f["depth_mm"][0] == 0 and f["depth_mm"][W + 2] == 0, f["depth_mm"][: W + 3])
    pose = f["world_from_body"] or {}
    check("frame pose", np.allclose(pose.get("translation", [0] * 3), [2.5, 2.0, 3.0]), pose)
scans = by_kind.get("lidar", [])
check("one scan", len(scans) == 1, len(scans))
if scans:
    s = scans[0]
    # JSON carries the shortest decimal of each f32: compare as f32.
    got = np.array(s["points"], dtype=np.float32)
    want = np.array(expect_points, dtype=np.float32)
    check("scan points", got.shape == want.shape and np.array_equal(got, want), f"{got.shape} vs {want.shape}")
    check("scan pose", np.allclose((s["world_from_body"] or {}).get("translation", [0] * 3), [2.0, 2.0, 3.0]), s)
outputs = by_kind.get("outputs", [[]])[0]
check("five outputs", len(outputs) == 5, outputs)
# Under rmw_zenoh an output key carries the DDS type name and the type hash:
# both must be what rosbags computes from the message definitions.
for output in outputs:
    parts = output["key"].split("/")
    topic = "/" + "/".join(parts if convention == "ros2-bridge" else parts[1:-2])
    want = key(topic, output["type"])
    check(f"output key of {output['type']}", output["key"] == want, f"{output['key']} vs {want}")
counters = by_kind.get("counters", [{}])[0]
check("truncated cloud counted", counters.get("lidar_malformed") == 1, counters)
check("wrong-frame image counted", counters.get("camera_malformed") == 1, counters)

if failures:
    print("\n".join(failures))
    print("probe output:", json.dumps(lines)[:3000])
    sys.exit(1)
print(f"{convention}: {len(lines)} probe lines, every check passed")
