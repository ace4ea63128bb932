#!/usr/bin/env python3
"""Reads an MCAP file with the mcap project's own Python readers (`mcap`,
`mcap-protobuf-support` for the Foxglove schemas, `mcap-ros2-support` for
CDR) and prints one JSON line per message, in log order:

    {"topic", "schema", "log_time", "message": <dict>,
     "scene": {entity id: entity}}   (SceneUpdates applied so far)

    python3 mcap_reader.py FILE.mcap
"""

import json
import sys

from google.protobuf import json_format
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

# Its folder is on the path (run as a script).
from scene_update import apply


def ros_to_dict(msg):
    """A decoded ROS 2 message (mcap-ros2-support's dynamic classes) as plain data."""
    if isinstance(msg, (list, tuple)):
        return [ros_to_dict(m) for m in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if hasattr(msg, "__slots__"):
        return {k: ros_to_dict(getattr(msg, k)) for k in msg.__slots__}
    return msg


def main():
    scenes = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoders(), Ros2Decoders()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            if schema.encoding == "protobuf":
                body = json_format.MessageToDict(decoded, preserving_proto_field_name=True)
            else:
                body = ros_to_dict(decoded)
            scene = scenes.setdefault(channel.topic, {})
            if schema.name == "foxglove.SceneUpdate":
                apply(scene, body)
            line = {"topic": channel.topic, "schema": schema.name, "log_time": message.log_time,
                    "message": body, "scene": scene}
            print(json.dumps(line))


if __name__ == "__main__":
    main()
