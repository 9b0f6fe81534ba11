#!/usr/bin/env python3
"""Write ROS 2 bags as a robot would record them, with rosbags' own writer, from koala runs.

Usage: python scripts/make_ros2_bag.py OUT_DIR RUN.mcap [RUN.mcap ...]

For each koala MCAP run (Foxglove protobuf, `koala synth --format mcap`) this writes a rosbag2
folder OUT_DIR/NAME/ (metadata.yaml + NAME.mcap, rosbags' MCAP storage) that koala did not
write: no `koala` metadata, other topic names, header stamps from a real ROS epoch, and

- /robot/camera/image/compressed  sensor_msgs/msg/CompressedImage  the run's PNG/JPEG frames
- /robot/camera/camera_info       sensor_msgs/msg/CameraInfo       every frame
- /vicon/camera                   geometry_msgs/msg/PoseStamped    the camera's ground truth at
                                  each frame: the recorded pose of a mapping run, the exact pose
                                  of an evaluation run; z-up planar orientation
- /vicon/robot                    geometry_msgs/msg/PoseStamped    the raw motion capture

and beside the MCAP file the import settings koala reads it by, NAME/NAME.koala.toml (topics,
the camera height from the run's calibration, the run's kind). koala then maps and localizes the
bag with `--dataset OUT_DIR/NAME/NAME.mcap`. Requirements: scripts/requirements.txt.
"""

import json
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

EPOCH_NS = 1_734_000_000_000_000_000
IMAGE = "/robot/camera/image/compressed"
INFO = "/robot/camera/camera_info"
POSE = "/vicon/camera"
MOCAP = "/vicon/robot"


def read_run(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = next(m for m in reader.iter_metadata() if m.name == "koala").metadata
        topics = ["/camera/image", "/camera/pose_exact", "/camera/pose_recorded", "/mocap/pose"]
        by_topic = {t: [] for t in topics}
        for _, ch, message, msg in reader.iter_decoded_messages(topics=topics):
            by_topic[ch.topic].append((message.log_time, msg))
    return meta, by_topic


def write_bag(out_dir, src):
    meta, run = read_run(src)
    name = Path(src).stem
    cal = json.loads(meta["calibration"])
    kind = meta["run_kind"]
    truth = "/camera/pose_recorded" if kind == "mapping" else "/camera/pose_exact"
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]

    def header(ns, frame):
        ns += EPOCH_NS
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)

    def pose_msg(ns, p):
        q = p.pose.orientation
        return T["geometry_msgs/msg/PoseStamped"](
            header=header(ns, "world"),
            pose=Pose(position=Point(x=p.pose.position.x, y=p.pose.position.y, z=0.0), orientation=Quat(x=q.x, y=q.y, z=q.z, w=q.w)),
        )

    bag = Path(out_dir) / name
    messages = []
    for ns, m in run["/mocap/pose"]:
        messages.append((ns, MOCAP, "geometry_msgs/msg/PoseStamped", pose_msg(ns, m)))
    for ns, m in run[truth]:
        messages.append((ns, POSE, "geometry_msgs/msg/PoseStamped", pose_msg(ns, m)))
    k = [cal["fx_px"], 0.0, cal["cx_px"], 0.0, cal["fy_px"], cal["cy_px"], 0.0, 0.0, 1.0]
    for ns, m in run["/camera/image"]:
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(ns, "camera"),
            height=cal["height_px"],
            width=cal["width_px"],
            distortion_model="plumb_bob",
            d=np.array(cal["distortion"], dtype=np.float64),
            k=np.array(k, dtype=np.float64),
            r=np.eye(3).reshape(9),
            p=np.array(k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0], dtype=np.float64),
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        )
        messages.append((ns, INFO, "sensor_msgs/msg/CameraInfo", info))
        image = T["sensor_msgs/msg/CompressedImage"](
            header=header(ns, "camera"), format=m.format, data=np.frombuffer(m.data, dtype=np.uint8)
        )
        messages.append((ns, IMAGE, "sensor_msgs/msg/CompressedImage", image))
    # A recorder logs by arrival: stable by time, topics interleaved.
    messages.sort(key=lambda x: x[0])
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic, msgtype in [(MOCAP, "geometry_msgs/msg/PoseStamped"), (POSE, "geometry_msgs/msg/PoseStamped"),
                               (INFO, "sensor_msgs/msg/CameraInfo"), (IMAGE, "sensor_msgs/msg/CompressedImage")]:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        for ns, topic, msgtype, msg in messages:
            writer.write(conns[topic], EPOCH_NS + ns, ts.serialize_cdr(msg, msgtype))
    # rosbags' MCAP storage is NAME/NAME.mcap, named in metadata.yaml.
    mcap = bag / f"{name}.mcap"
    if not mcap.is_file():
        raise SystemExit(f"{bag}: rosbags wrote no {mcap.name}")
    settings = (
        f'image = "{IMAGE}"\ncamera_info = "{INFO}"\npose = "{POSE}"\nmocap = "{MOCAP}"\n'
        f'height_m = {cal["height_m"]!r}\nrobot_from_camera = {cal["robot_from_camera"]!r}\nkind = "{kind}"\n'
    )
    (bag / f"{name}.koala.toml").write_text(settings)
    print(f"{src} -> {mcap} ({len(messages)} messages)")
    return mcap


def main(argv):
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    for src in argv[2:]:
        write_bag(argv[1], src)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
