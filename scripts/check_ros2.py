#!/usr/bin/env python3
"""Decode every message of a koala ROS 2 bag with the reference readers, and compare it with the
Foxglove MCAP koala writes of the same run.

Usage: python scripts/check_ros2.py BAG.mcap [SAME_RUN.mcap]

- rosbags (its rosbag2 Reader) opens the bag, builds each message type from the bag's own
  `ros2msg` definition (not a built-in typestore, so the schema texts are checked too) and
  deserialises every message;
- mcap-ros2-support decodes every message again from the same definitions;
- the per-frame topics hold one message a frame, stamped with the frame's log time; frame ids
  are REP 105's (`map`, `base_link`) and `camera_optical`; `/tf_static` is offered transient
  local;
- with SAME_RUN (`koala synth --format mcap` of the same scenario and run), every image's bytes,
  every exact and recorded pose and every mocap sample equal the Foxglove file's.

Exits non-zero on any failure. Requirements: scripts/requirements.txt.
"""

import math
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

PER_FRAME = ["/tf", "/camera/camera_info", "/camera/pose_exact"]
IMAGE_TOPICS = ["/camera/image_raw", "/camera/image_raw/compressed"]
FRAME_IDS = {
    "/tf": "map",
    "/tf_static": "base_link",
    "/camera/camera_info": "camera_optical",
    "/camera/pose_exact": "map",
    "/camera/pose_recorded": "map",
    "/mocap/pose": "map",
    "/camera/image_raw": "camera_optical",
    "/camera/image_raw/compressed": "camera_optical",
}


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def yaw(q):
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def read_rosbags(path, errors):
    """Every message through rosbags, typed from the bag's own definitions."""
    out = []
    store = get_typestore(Stores.EMPTY)
    with Reader(path) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            if conn.topic == "/tf_static":
                qos = conn.ext.offered_qos_profiles
                if not qos or qos[0].durability.name != "TRANSIENT_LOCAL":
                    errors.append(f"/tf_static is not offered transient local: {qos}")
        for conn, t, raw in reader.messages():
            out.append((conn.topic, t, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def check(path, same_run):
    errors = []
    messages = read_rosbags(path, errors)
    counts = Counter(topic for topic, _, _ in messages)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory()])
        if reader.get_header().profile != "ros2":
            errors.append(f"profile {reader.get_header().profile!r}, expected 'ros2'")
        again = Counter(ch.topic for _, ch, _, _ in reader.iter_decoded_messages())
    if again != counts:
        errors.append(f"mcap-ros2-support decoded {dict(again)}, rosbags {dict(counts)}")

    images = [t for t in IMAGE_TOPICS if counts[t]]
    if len(images) != 1:
        errors.append(f"expected one image topic, found {images}")
    frames = counts[images[0]] if images else 0
    for topic in PER_FRAME:
        if counts[topic] != frames:
            errors.append(f"{topic}: {counts[topic]} messages for {frames} frames")
    if counts["/tf_static"] != 1:
        errors.append(f"/tf_static: {counts['/tf_static']} messages, expected 1")
    for topic, t, msg in messages:
        header = getattr(msg, "header", None) or (msg.transforms[0].header if topic.startswith("/tf") else None)
        if header is None:
            continue
        want = FRAME_IDS.get(topic)
        if want and header.frame_id != want:
            errors.append(f"{topic}: frame_id {header.frame_id!r}, expected {want!r}")
            break
        if stamp_ns(header) != t:
            errors.append(f"{topic}: stamp {stamp_ns(header)} ns differs from its log time {t} ns")
            break

    if same_run:
        compare(messages, images[0] if images else None, same_run, errors)
    for topic in sorted(counts):
        print(f"  {topic}: {counts[topic]} messages")
    if errors:
        for e in errors:
            print(f"{path}: {e}", file=sys.stderr)
        return False
    print(f"{path}: ok, {len(messages)} messages decoded by rosbags and by mcap-ros2-support")
    return True


def compare(messages, image_topic, fox_path, errors):
    """The bag's images, poses and mocap against koala's Foxglove MCAP of the same run."""
    fox = {}
    with open(fox_path, "rb") as f:
        topics = ["/camera/image", "/camera/pose_exact", "/camera/pose_recorded", "/mocap/pose"]
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory()])
        for _, ch, message, msg in reader.iter_decoded_messages(topics=topics):
            fox.setdefault(ch.topic, []).append((message.log_time, msg))
    bag = {}
    for topic, t, msg in messages:
        bag.setdefault(topic, []).append((t, msg))
    pairs = [
        (image_topic, "/camera/image", lambda m: bytes(m.data), lambda m: bytes(m.data)),
        ("/camera/pose_exact", "/camera/pose_exact", None, None),
        ("/camera/pose_recorded", "/camera/pose_recorded", None, None),
        ("/mocap/pose", "/mocap/pose", None, None),
    ]
    for ros_topic, fox_topic, ros_value, fox_value in pairs:
        a, b = bag.get(ros_topic, []), fox.get(fox_topic, [])
        if len(a) != len(b):
            errors.append(f"{ros_topic}: {len(a)} messages, the Foxglove file's {fox_topic} has {len(b)}")
            continue
        for (ta, ma), (tb, mb) in zip(a, b):
            if ta != tb:
                errors.append(f"{ros_topic}: time {ta} ns, the Foxglove file's {tb} ns")
                break
            if ros_value:
                same = ros_value(ma) == fox_value(mb)
            else:
                p, q = ma.pose.position, mb.pose.position
                same = (p.x, p.y) == (q.x, q.y) and abs(yaw(ma.pose.orientation) - yaw(mb.pose.orientation)) < 1e-12
            if not same:
                errors.append(f"{ros_topic} at {ta} ns differs from the Foxglove file's {fox_topic}")
                break


def main(argv):
    if len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    return 0 if check(argv[1], argv[2] if len(argv) == 3 else None) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
