#!/usr/bin/env python3
"""Write a cograph frame folder as a ROS 2 bag, with the rosbags package.

The bag holds the run on the topics `cogctl build --bag` reads by default
(README "With ROS 2 and Foxglove"): camera info, the depth image (16UC1 in
millimetres, or 32FC1 in metres), the FO image (rgb8), the per-instance
features (cograph_msgs/msg/InstanceFeatures, from ros2/cograph_msgs), the
camera's pose on /tf (map -> camera_optical) and the occupancy grid on /map.
Every message is stamped with the frame's time from poses.txt.

It is the writer the interop test uses (clients/cogctl/tests/bag.rs): code
nobody on this project wrote (rosbags) makes the bag, and `cogctl build
--bag` must read the same run from it as `cogctl build` from the folder.

    python3 scripts/frames_to_bag.py FRAMES_DIR OUT [--storage mcap|sqlite3]
        [--depth-encoding 16UC1|32FC1] [--poses tf|tf-chain|odometry]
        [--fo-encoding rgb8|bgr8]
        [--drop-fo-every N] [--dim 384]
"""

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image as PilImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

REPO = Path(__file__).resolve().parent.parent
FEATURES_MSG = REPO / "ros2/cograph_msgs/msg/InstanceFeatures.msg"
FEATURES_TYPE = "cograph_msgs/msg/InstanceFeatures"


def typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(FEATURES_MSG.read_text(), FEATURES_TYPE))
    return ts


def poses(path):
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.append([float(x) for x in line.split()])
    return out


def occupancy(folder):
    """map.yaml + map.pgm as OccupancyGrid cells: 100 occupied, 0 not (the
    folder's rule: the pixel's occupancy probability above occupied_thresh),
    row-major from the bottom row."""
    meta = YAML(typ="safe").load((folder / "map.yaml").read_text())
    pgm = np.array(PilImage.open(folder / meta["image"]), dtype=np.float32) / 255.0
    p = pgm if int(meta.get("negate", "0")) else 1.0 - pgm
    occupied = p > np.float32(float(meta["occupied_thresh"]))
    cells = np.where(occupied[::-1], 100, 0).astype(np.int8)
    origin = [float(x) for x in meta["origin"]]
    return float(meta["resolution"]), origin, cells


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("frames", type=Path, help="the frame folder (cogctl frames render --out)")
    ap.add_argument("out", type=Path, help="the bag folder to create")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--depth-encoding", choices=["16UC1", "32FC1"], default="16UC1")
    ap.add_argument("--poses", choices=["tf", "tf-chain", "odometry"], default="tf",
                    help="the camera's pose as map -> camera_optical on /tf (default); as map -> base_link on "
                         "/tf with base_link -> camera_optical (identity) on /tf_static; or as nav_msgs/Odometry "
                         "on /odom")
    ap.add_argument("--fo-encoding", choices=["rgb8", "bgr8"], default="rgb8",
                    help="bgr8 writes the FO image's channels reversed (a bag cogctl must refuse)")
    ap.add_argument("--drop-fo-every", type=int, default=0, metavar="N",
                    help="leave out the FO image of every Nth frame (0, N, 2N, ...), as a segmenter that fell behind")
    ap.add_argument("--dim", type=int, default=384, help="floats per feature (the shipped table's: 384)")
    a = ap.parse_args()

    ts = typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    camera = json.loads((a.frames / "camera.json").read_text())
    runs = poses(a.frames / "poses.txt")
    storage = StoragePlugin.MCAP if a.storage == "mcap" else StoragePlugin.SQLITE3

    def stamp(t):
        ns = round(t * 1e9)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), ns

    with Writer(a.out, version=9, storage_plugin=storage) as w:
        def channel(topic, typename):
            return w.add_connection(topic, typename, typestore=ts)

        def put(conn, ns, msg):
            w.write(conn, ns, ts.serialize_cdr(msg, msg.__msgtype__))

        info = channel("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo")
        depth = channel("/camera/depth/image", "sensor_msgs/msg/Image")
        fo = channel("/cograph/fo", "sensor_msgs/msg/Image")
        feats = channel("/cograph/features", FEATURES_TYPE)
        if a.poses == "odometry":
            odom = channel("/odom", "nav_msgs/msg/Odometry")
        else:
            tf = channel("/tf", "tf2_msgs/msg/TFMessage")
        if a.poses == "tf-chain":
            static = channel("/tf_static", "tf2_msgs/msg/TFMessage")
        grid = channel("/map", "nav_msgs/msg/OccupancyGrid")
        width, height = camera["width"], camera["height"]

        t0, ns0 = stamp(runs[0][0])
        resolution, origin, cells = occupancy(a.frames)
        Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        put(grid, ns0, T["nav_msgs/msg/OccupancyGrid"](
            header=Header(stamp=t0, frame_id="map"),
            info=T["nav_msgs/msg/MapMetaData"](
                map_load_time=t0, resolution=resolution, width=cells.shape[1], height=cells.shape[0],
                origin=Pose(position=Point(x=origin[0], y=origin[1], z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))),
            data=cells.reshape(-1)))
        Vector3 = T["geometry_msgs/msg/Vector3"]
        if a.poses == "tf-chain":
            put(static, ns0, T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
                header=Header(stamp=t0, frame_id="base_link"), child_frame_id="camera_optical",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))]))
        for i, (t, x, y, z, qx, qy, qz, qw) in enumerate(runs):
            st, ns = stamp(t)
            h = Header(stamp=st, frame_id="camera_optical")
            base = a.frames / "frames" / f"{i:06d}"
            k = np.array([camera["fx"], 0, camera["cx"], 0, camera["fy"], camera["cy"], 0, 0, 1], dtype=np.float64)
            put(info, ns, T["sensor_msgs/msg/CameraInfo"](
                header=h, height=height, width=width, distortion_model="plumb_bob",
                d=np.zeros(5), k=k, r=np.eye(3).reshape(-1),
                p=np.array([k[0], 0, k[2], 0, 0, k[4], k[5], 0, 0, 0, 1, 0], dtype=np.float64),
                binning_x=0, binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))
            if a.poses == "odometry":
                zero = Vector3(x=0.0, y=0.0, z=0.0)
                put(odom, ns, T["nav_msgs/msg/Odometry"](
                    header=Header(stamp=st, frame_id="map"), child_frame_id="camera_optical",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=Pose(position=Point(x=x, y=y, z=z), orientation=Quat(x=qx, y=qy, z=qz, w=qw)),
                        covariance=np.zeros(36)),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36))))
            else:
                child = "base_link" if a.poses == "tf-chain" else "camera_optical"
                tr = T["geometry_msgs/msg/TransformStamped"](
                    header=Header(stamp=st, frame_id="map"), child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=Vector3(x=x, y=y, z=z), rotation=Quat(x=qx, y=qy, z=qz, w=qw)))
                put(tf, ns, T["tf2_msgs/msg/TFMessage"](transforms=[tr]))

            units = np.array(PilImage.open(base.with_suffix(".depth.png")), dtype=np.uint16)
            if a.depth_encoding == "16UC1":
                data, step = units.astype("<u2").tobytes(), width * 2
            else:
                metres = units.astype(np.float32) * np.float32(camera["depth_scale"])
                data, step = metres.astype("<f4").tobytes(), width * 4
            Image = T["sensor_msgs/msg/Image"]
            put(depth, ns, Image(header=h, height=height, width=width, encoding=a.depth_encoding,
                                 is_bigendian=0, step=step, data=np.frombuffer(data, dtype=np.uint8)))
            rgb = np.array(PilImage.open(base.with_suffix(".fo.png")).convert("RGB"), dtype=np.uint8)
            if a.fo_encoding == "bgr8":
                rgb = np.ascontiguousarray(rgb[:, :, ::-1])
            if not (a.drop_fo_every and i % a.drop_fo_every == 0):
                put(fo, ns, Image(header=h, height=height, width=width, encoding=a.fo_encoding, is_bigendian=0,
                                  step=width * 3, data=rgb.reshape(-1)))
            rows = np.fromfile(base.with_suffix(".features.f32"), dtype="<f4")
            put(feats, ns, T[FEATURES_TYPE](header=h, dim=a.dim, data=rows.astype(np.float32)))
    print(f"{len(runs)} frames into {a.out} ({a.storage}, depth {a.depth_encoding})")


if __name__ == "__main__":
    main()
