#!/usr/bin/env python3
"""Independent readers of daji bags for tests/bag.rs.

  read_bag.py read BAG_DIR     decode every message with PyPI mcap + mcap-ros2-support (each
                               .mcap file) and with rosbags (the folder, via metadata.yaml);
                               print per-topic counts of each, gaps in the daji seq numbers,
                               how many states were recorded since each topic's first message
                               and each node's skipped periods (from /diagnostics)
  read_bag.py keys BAG_DIR     each ROS 2 wire topic's messages as identities, in log order,
                               from both readers: header stamp (ns), /lowcmd's CRC; plus the
                               latched topics' contents (robot description meshes, static
                               frames)
  read_bag.py stream FILE      stream a (possibly truncated) MCAP file with mcap's
                               NonSeekingReader; print how many messages came before it ended
Prints one JSON line.
"""
import json
import sys
from pathlib import Path


def read(bag):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    out = {"mcap": {}, "rosbags": {}, "seq_gaps": {}, "types": {}, "robot_description_bytes": 0,
           "states_since_first": {}, "skipped_periods": {}}
    last_seq = {}
    first_ns = {}
    state_ns = []
    for f in sorted(Path(bag).glob("*.mcap")):
        for m in read_ros2_messages(str(f)):
            t = m.channel.topic
            out["mcap"][t] = out["mcap"].get(t, 0) + 1
            out["types"][t] = m.schema.name
            first_ns.setdefault(t, m.log_time_ns)
            if t == "/daji/iox/robot_state":
                state_ns.append(m.log_time_ns)
            seq = getattr(m.ros_msg, "seq", None)
            if seq is not None and t != "/daji/iox/diagnostics":
                if t in last_seq and seq != last_seq[t] + 1:
                    out["seq_gaps"][t] = out["seq_gaps"].get(t, 0) + 1
                last_seq[t] = seq
            if t == "/daji/iox/diagnostics":
                # Each node's own count of the periods it skipped (cumulative, so keep the max).
                for st in m.ros_msg.status:
                    kv = {v.key: v.value for v in st.values}
                    if "skipped_periods" in kv:
                        k = st.name
                        out["skipped_periods"][k] = max(out["skipped_periods"].get(k, 0),
                                                        int(kv["skipped_periods"]))
            if t == "/robot_description":
                out["robot_description_bytes"] = len(m.ros_msg.data)
    # How many states were recorded from each topic's first message on: a topic whose publisher
    # started late (Act after the recorder) is compared with these, not with all states.
    for t, t0 in first_ns.items():
        out["states_since_first"][t] = sum(1 for ns in state_ns if ns >= t0)
    with AnyReader([Path(bag)]) as r:
        for c, _t, raw in r.messages():
            r.deserialize(raw, c.msgtype)
            out["rosbags"][c.topic] = out["rosbags"].get(c.topic, 0) + 1
    print(json.dumps(out))


WIRE = ["/joint_states", "/imu", "/tf", "/daji/joint_command", "/lowcmd", "/diagnostics"]


def key(topic, msg):
    if topic == "/lowcmd":
        return msg.crc
    if topic == "/tf":
        return msg.transforms[0].header.stamp.sec * 10**9 + msg.transforms[0].header.stamp.nanosec
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def keys(bag):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    out = {"mcap": {t: [] for t in WIRE}, "rosbags": {t: [] for t in WIRE},
           "robot_description_meshes": [], "tf_static_frames": []}
    for f in sorted(Path(bag).glob("*.mcap")):
        for m in read_ros2_messages(str(f)):
            t = m.channel.topic
            if t in WIRE:
                out["mcap"][t].append(key(t, m.ros_msg))
            elif t == "/robot_description":
                out["robot_description_meshes"].append(m.ros_msg.data.count("<mesh "))
            elif t == "/tf_static":
                out["tf_static_frames"].append(len(m.ros_msg.transforms))
    with AnyReader([Path(bag)]) as r:
        for c, _t, raw in r.messages():
            if c.topic in WIRE:
                out["rosbags"][c.topic].append(key(c.topic, r.deserialize(raw, c.msgtype)))
    print(json.dumps(out))


def stream(path):
    from mcap.reader import NonSeekingReader

    n = 0
    err = None
    with open(path, "rb") as f:
        try:
            for _schema, _channel, _message in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception as e:  # the truncated end
            err = f"{type(e).__name__}: {e}"
    print(json.dumps({"messages": n, "ended_with": err}))


if __name__ == "__main__":
    {"read": read, "keys": keys, "stream": stream}[sys.argv[1]](sys.argv[2])
