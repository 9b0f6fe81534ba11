#!/usr/bin/env python3
"""Decode every message of every channel of koala MCAP files with the reference readers.

Usage: python scripts/check_mcap.py FILE.mcap [FILE.mcap ...]

For each file it checks that the `koala` metadata record exists, that every known topic has
the expected schema name and encoding, decodes every message (protobuf through
mcap_protobuf's DecoderFactory, JSON through json.loads), checks time order, sequence numbers,
the per-frame join and the first image (PNG/JPEG magic and, for PNG, its size against the
calibration), and prints a per-channel summary. Exits non-zero on any failure.
Requirements: scripts/requirements.txt.
"""

import json
import struct
import sys
from collections import Counter, defaultdict

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8"

# topic -> (allowed schema names, schema encoding, message encoding)
EXPECTED = {
    "/camera/image": ({"foxglove.CompressedImage", "foxglove.RawImage"}, "protobuf", "protobuf"),
    "/camera/calibration": ({"foxglove.CameraCalibration"}, "protobuf", "protobuf"),
    "/camera/pose_exact": ({"foxglove.PoseInFrame"}, "protobuf", "protobuf"),
    "/camera/pose_recorded": ({"foxglove.PoseInFrame"}, "protobuf", "protobuf"),
    "/mocap/pose": ({"foxglove.PoseInFrame"}, "protobuf", "protobuf"),
    "/labels/class_mask": ({"foxglove.CompressedImage"}, "protobuf", "protobuf"),
    "/labels/id_mask": ({"foxglove.CompressedImage"}, "protobuf", "protobuf"),
    "/labels/id_table": ({"koala.IdTable"}, "jsonschema", "json"),
}
REQUIRED_TOPICS = ["/camera/image", "/camera/calibration", "/camera/pose_exact"]
PER_FRAME = [t for t in EXPECTED if t != "/mocap/pose"]
METADATA_KEYS = [
    "run_name", "run_kind", "scenario_toml", "koala_version", "seed", "fps", "mocap_rate_hz",
    "image_format", "calibration",
]


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json":
            return lambda data: json.loads(data)
        return None


def png_size(data):
    if data[:8] != PNG_MAGIC or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def check(path):
    errors = []
    counts = Counter()
    frames = defaultdict(set)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            return [f"{path}: no summary section"], counts
        topics = {}
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            topics[ch.topic] = schema.name if schema else None
            if ch.topic in EXPECTED:
                names, senc, menc = EXPECTED[ch.topic]
                if schema is None or schema.name not in names or schema.encoding != senc or ch.message_encoding != menc:
                    errors.append(
                        f"{ch.topic}: schema {schema.name if schema else None!r} "
                        f"({schema.encoding if schema else None}), messages {ch.message_encoding!r}; "
                        f"expected one of {sorted(names)} ({senc}), messages {menc!r}"
                    )
        for t in REQUIRED_TOPICS:
            if t not in topics:
                errors.append(f"channel {t} missing")

        meta = None
        for md in reader.iter_metadata():
            if md.name == "koala":
                meta = md.metadata
        if meta is None:
            errors.append("metadata record `koala` missing")
            calibration = None
        else:
            for k in METADATA_KEYS:
                if k not in meta:
                    errors.append(f"metadata `koala`: key {k!r} missing")
            calibration = json.loads(meta.get("calibration", "null"))

        last_time = -1
        last_seq = {}
        first_image_checked = False
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            if message.log_time < last_time:
                errors.append(f"{topic} seq {message.sequence}: log time goes back")
            last_time = message.log_time
            if topic in last_seq and topic != "/mocap/pose" and message.sequence <= last_seq[topic]:
                errors.append(f"{topic} seq {message.sequence}: sequence not increasing")
            last_seq[topic] = message.sequence
            if topic in PER_FRAME:
                frames[message.sequence].add(topic)
            if hasattr(decoded, "timestamp"):
                ns = decoded.timestamp.seconds * 1_000_000_000 + decoded.timestamp.nanos
                if ns != message.log_time:
                    errors.append(f"{topic} seq {message.sequence}: timestamp {ns} != log time {message.log_time}")
            if topic == "/camera/image" and not first_image_checked:
                first_image_checked = True
                if schema.name == "foxglove.CompressedImage":
                    data = bytes(decoded.data)
                    if decoded.format == "png":
                        size = png_size(data)
                        if size is None:
                            errors.append("first image: not a PNG")
                        elif calibration and size != (calibration["width_px"], calibration["height_px"]):
                            errors.append(f"first image: PNG is {size}, calibration {calibration['width_px']}x{calibration['height_px']}")
                    elif decoded.format == "jpeg":
                        if data[:2] != JPEG_MAGIC:
                            errors.append("first image: not a JPEG")
                    else:
                        errors.append(f"first image: format {decoded.format!r}")
                else:
                    if decoded.encoding != "rgb8" or len(decoded.data) != decoded.step * decoded.height:
                        errors.append("first image: raw image is not rgb8 of step*height bytes")
            if topic == "/camera/calibration" and calibration:
                if (decoded.width, decoded.height) != (calibration["width_px"], calibration["height_px"]):
                    errors.append(f"calibration seq {message.sequence}: size differs from metadata")
                if decoded.distortion_model != "plumb_bob" or len(decoded.D) != 5 or len(decoded.K) != 9:
                    errors.append(f"calibration seq {message.sequence}: not plumb_bob with 5 D and 9 K")
            if topic == "/labels/id_table":
                if decoded.get("index") != message.sequence or not isinstance(decoded.get("ids"), list):
                    errors.append(f"id_table seq {message.sequence}: bad table")
        if not first_image_checked:
            errors.append("no image messages")
        for seq, got in sorted(frames.items()):
            missing = [t for t in REQUIRED_TOPICS if t not in got]
            if missing:
                errors.append(f"frame seq {seq}: missing {missing}")
                break
        stats = summary.statistics
        if stats is not None and stats.message_count != sum(counts.values()):
            errors.append(f"statistics say {stats.message_count} messages, decoded {sum(counts.values())}")
    return errors, counts


def main(argv):
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    failed = False
    for path in argv[1:]:
        try:
            errors, counts = check(path)
        except Exception as e:  # any reader or decoder failure is a failed check
            errors, counts = [f"{type(e).__name__}: {e}"], Counter()
        status = "FAIL" if errors else "ok"
        print(f"{path}: {status}, {sum(counts.values())} messages")
        for topic, n in sorted(counts.items()):
            print(f"  {topic:24} {n}")
        for e in errors[:20]:
            print(f"  error: {e}")
        failed |= bool(errors)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
