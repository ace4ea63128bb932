#!/usr/bin/env python3
"""A small client of the Foxglove WebSocket protocol (foxglove.websocket.v1),
written from its specification with `websockets` and `protobuf`, nothing of
Foxglove's or cograph's: it connects, waits for the channels it is asked
for to be advertised, subscribes, decodes each message with the protobuf
schema the advertisement carried, and prints one JSON line per message:

    {"topic": ..., "schema": ..., "message": <the message as a dict>,
     "scene": {entity id: entity}}   ("scene": SceneUpdates applied so far)

    python3 foxglove_client.py ws://127.0.0.1:PORT TOPIC... [--seconds S]
"""

import argparse
import asyncio
import base64
import json
import struct
import sys

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory

# Its folder is on the path (run as a script).
from scene_update import apply

# The Foxglove SDK (0.20 on) negotiates foxglove.sdk.v1: the messages of
# foxglove.websocket.v1 under a new name (README "With ROS 2 and Foxglove").
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def message_class(schema_name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    # A file can be added once the files it imports are in.
    while pending:
        rest = []
        for f in pending:
            try:
                pool.Add(f)
            except (TypeError, KeyError):
                rest.append(f)
        if len(rest) == len(pending):
            raise SystemExit(f"cannot build the schema {schema_name}")
        pending = rest
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("url")
    ap.add_argument("topics", nargs="+")
    ap.add_argument("--seconds", type=float, default=60.0, help="stop after this long")
    a = ap.parse_args()
    scenes = {t: {} for t in a.topics}
    subscribed = {}  # subscription id -> (topic, schema name, class)
    async with websockets.connect(a.url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
        loop = asyncio.get_running_loop()
        end = loop.time() + a.seconds
        while loop.time() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=end - loop.time())
            except asyncio.TimeoutError:
                break
            if isinstance(raw, str):
                op = json.loads(raw)
                if op.get("op") != "advertise":
                    continue
                subs = []
                for ch in op["channels"]:
                    if ch["topic"] in a.topics and ch["topic"] not in [s[0] for s in subscribed.values()]:
                        assert ch["encoding"] == "protobuf", ch
                        sid = len(subscribed) + 1
                        subscribed[sid] = (ch["topic"], ch["schemaName"], message_class(ch["schemaName"], ch["schema"]))
                        subs.append({"id": sid, "channelId": ch["id"]})
                if subs:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if raw[0] != MESSAGE_DATA:
                continue
            sid, _ = struct.unpack_from("<IQ", raw, 1)
            topic, schema, cls = subscribed[sid]
            msg = json_format.MessageToDict(cls.FromString(raw[13:]), preserving_proto_field_name=True)
            if schema == "foxglove.SceneUpdate":
                apply(scenes[topic], msg)
            print(json.dumps({"topic": topic, "schema": schema, "message": msg, "scene": scenes[topic]}), flush=True)


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except (KeyboardInterrupt, BrokenPipeError):
        sys.exit(0)
