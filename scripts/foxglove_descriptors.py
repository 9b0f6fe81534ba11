#!/usr/bin/env python3
"""Regenerate koala's Foxglove protobuf descriptor sets under synth/schemas/.

Each `foxglove.X` schema that koala writes to MCAP is stored as a binary
`google.protobuf.FileDescriptorSet` (the file and all of its dependencies, e.g.
google/protobuf/timestamp.proto), exactly as `mcap_protobuf.schema.build_file_descriptor_set`
builds it. The Rust writer embeds them with `include_bytes!`.

Usage:
    python scripts/foxglove_descriptors.py            # write synth/schemas/*.bin
    python scripts/foxglove_descriptors.py --print    # also print every message's fields

Requires the pinned packages in scripts/requirements.txt.
"""

import argparse
import pathlib
import sys

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap_protobuf.schema import build_file_descriptor_set

MESSAGES = [CompressedImage, RawImage, CameraCalibration, PoseInFrame]

FIELD_TYPES = {
    1: "double", 2: "float", 3: "int64", 4: "uint64", 5: "int32", 6: "fixed64", 7: "fixed32",
    8: "bool", 9: "string", 11: "message", 12: "bytes", 13: "uint32", 14: "enum",
    15: "sfixed32", 16: "sfixed64", 17: "sint32", 18: "sint64",
}


def print_fields(fds):
    for file in fds.file:
        print(f"# {file.name} (package {file.package})")
        for msg in file.message_type:
            print(f"message {file.package}.{msg.name}")
            for f in msg.field:
                label = "repeated " if f.label == 3 else ""
                ty = f.type_name or FIELD_TYPES.get(f.type, str(f.type))
                print(f"  {label}{ty} {f.name} = {f.number}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent.parent / "synth" / "schemas"))
    parser.add_argument("--print", action="store_true", help="print the fields of every message")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for cls in MESSAGES:
        fds = build_file_descriptor_set(cls)
        name = cls.DESCRIPTOR.full_name
        path = out / f"{name}.bin"
        data = fds.SerializeToString(deterministic=True)
        path.write_bytes(data)
        print(f"{path}: {name}, {len(fds.file)} files, {len(data)} bytes", file=sys.stderr)
        if args.print:
            print_fields(fds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
