#!/usr/bin/env python3
"""An independent Foxglove WebSocket client for daji's live view tests, written from the
protocol's specification (subprotocol foxglove.sdk.v1; PyPI websockets, and protobuf to decode
the foxglove.* schemas from the descriptors the server advertises).

  client.py watch URL SECONDS    subscribe to every advertised channel for SECONDS; decode each
                                 message (JSON, or protobuf from the advertised schema); fetch
                                 the robot model's first mesh and a file outside it
  client.py stall URL SECONDS    subscribe to every channel, then stop reading for SECONDS
                                 (the socket's buffers fill); then read again briefly
Prints one JSON line.
"""
import base64
import json
import re
import struct
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
OP_FETCH_ASSET_RESPONSE = 0x04


def protobuf_class(schema_name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def handshake(ws):
    """serverInfo, then the advertisements (they may come in several messages)."""
    info = json.loads(ws.recv(timeout=10))
    assert info["op"] == "serverInfo", info
    channels = {}
    deadline = time.time() + 5
    while time.time() < deadline:
        try:
            m = ws.recv(timeout=0.5)
        except TimeoutError:
            if channels:
                break
            continue
        if isinstance(m, str):
            j = json.loads(m)
            if j["op"] == "advertise":
                for c in j["channels"]:
                    channels[c["id"]] = c
    return info, channels


def subscribe_all(ws, channels):
    subs = {}
    for i, (cid, c) in enumerate(sorted(channels.items()), start=1):
        subs[i] = c
    ws.send(json.dumps({"op": "subscribe",
                        "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
    return subs


def decoder(c):
    if c["encoding"] == "json":
        return lambda b: json.loads(b)
    if c["encoding"] == "protobuf":
        cls = protobuf_class(c["schemaName"], c["schema"])
        return lambda b: MessageToDict(cls.FromString(b), preserving_proto_field_name=True)
    raise ValueError(f"unexpected encoding {c['encoding']}")


def fetch_asset(ws, uri, request_id):
    ws.send(json.dumps({"op": "fetchAsset", "uri": uri, "requestId": request_id}))
    deadline = time.time() + 10
    while time.time() < deadline:
        m = ws.recv(timeout=10)
        if isinstance(m, bytes) and m[0] == OP_FETCH_ASSET_RESPONSE:
            rid, status, elen = struct.unpack_from("<IBI", m, 1)
            if rid != request_id:
                continue
            err = m[10:10 + elen].decode()
            data = m[10 + elen:]
            return {"status": status, "error": err, "bytes": len(data), "head": data[:5].decode("latin1")}
    return {"status": -1, "error": "no response"}


def watch(url, seconds):
    with connect(url, subprotocols=[SUBPROTOCOL], max_size=2**26) as ws:
        info, channels = handshake(ws)
        subs = subscribe_all(ws, channels)
        decode = {i: decoder(c) for i, c in subs.items()}
        out = {"subprotocol": ws.subprotocol, "capabilities": info.get("capabilities", []),
               "channels": {c["topic"]: {"encoding": c["encoding"], "schema": c["schemaName"]}
                            for c in channels.values()},
               "count": {}, "rate_hz": {}, "decode_errors": 0, "first": {}}
        first_t, last_t = {}, {}
        t0 = time.time()
        description = None
        while time.time() - t0 < seconds:
            try:
                m = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if not isinstance(m, bytes) or m[0] != OP_MESSAGE_DATA:
                continue
            sub, log_ns = struct.unpack_from("<IQ", m, 1)
            topic = subs[sub]["topic"]
            try:
                msg = decode[sub](m[13:])
            except Exception:
                out["decode_errors"] += 1
                continue
            out["count"][topic] = out["count"].get(topic, 0) + 1
            first_t.setdefault(topic, log_ns)
            last_t[topic] = log_ns
            if topic not in out["first"]:
                out["first"][topic] = summary(topic, msg)
            if topic == "/robot_description":
                description = msg["data"]
        for t, n in out["count"].items():
            span = (last_t[t] - first_t[t]) / 1e9
            out["rate_hz"][t] = (n - 1) / span if span > 0 and n > 1 else 0.0
        meshes = re.findall(r'filename="([^"]+)"', description or "")
        out["meshes"] = len(meshes)
        if meshes:
            out["mesh_fetch"] = fetch_asset(ws, meshes[0], 1)
            out["outside_fetch"] = fetch_asset(ws, "package://daji_robot/../../Cargo.toml", 2)
    print(json.dumps(out))


def summary(topic, msg):
    """A few facts about one decoded message."""
    if "transforms" in msg:
        tr = msg["transforms"]
        return {"transforms": len(tr),
                "frames": sorted(f"{t['parent_frame_id']}>{t['child_frame_id']}" for t in tr)[:3]}
    if "joints" in msg and isinstance(msg["joints"], list):
        return {"joints": len(msg["joints"]), "first": msg["joints"][0].get("name")}
    if topic == "/robot_description":
        return {"bytes": len(msg["data"])}
    return {k: msg[k] for k in list(msg)[:8]}


def stall(url, seconds):
    """Subscribes to everything, then reads nothing: the receive queue holds one message, so the
    server's socket fills and its per-client queue drops the oldest."""
    with connect(url, subprotocols=[SUBPROTOCOL], max_size=2**26, max_queue=1) as ws:
        _info, channels = handshake(ws)
        subscribe_all(ws, channels)
        time.sleep(seconds)
        n = 0
        t0 = time.time()
        while time.time() - t0 < 2:
            try:
                ws.recv(timeout=0.5)
                n += 1
            except TimeoutError:
                pass
        print(json.dumps({"stalled_s": seconds, "read_after": n}))


if __name__ == "__main__":
    {"watch": watch, "stall": stall}[sys.argv[1]](sys.argv[2], float(sys.argv[3]))
