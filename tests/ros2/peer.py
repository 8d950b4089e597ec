#!/usr/bin/env python3
"""An independent DDS peer for daji's ROS 2 bridge tests: Eclipse Cyclone DDS (PyPI `cyclonedds`)
with its own IDL definitions of the ROS 2 / Unitree messages, written from their .msg files.

  peer.py say TEXT [--repeat S]           publish std_msgs/String on rt/daji/instruction
  peer.py listen SECONDS [--keys]         subscribe rt/joint_states, rt/imu, rt/tf, rt/lowcmd,
                                          rt/daji/joint_command, rt/diagnostics and (late-joining,
                                          transient local) rt/robot_description, rt/tf_static; print
                                          a JSON summary (counts, CRC checks; --keys: each message's
                                          stamp or CRC, to compare with a bag)
  peer.py bad SECONDS                     publish malformed instructions: a 1 MB string, invalid
                                          UTF-8 and a wrong type on rt/daji/instruction
  peer.py robot SECONDS                   play a G1 motor board: LowState at 500 Hz on rt/lowstate
                                          (a few with a bad CRC), check every rt/lowcmd
  peer.py estop                           publish std_msgs/Bool true on rt/daji/estop
Every mode prints one JSON line on stdout.
"""
import json
import math
import os
import re
import struct
import sys
import time
from dataclasses import dataclass, field

from cyclonedds.core import Qos, Policy
from cyclonedds.util import duration
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int16, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class RawString(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    """Same wire type name, but the CDR string's bytes as octets: lets us send invalid UTF-8."""
    data: sequence[uint8]


@dataclass
class Int32(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    """A std_msgs/Int32 payload under the String type name: the wrong type on the topic."""
    data: int32


@dataclass
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: array[float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: array[float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: array[float64, 9]


@dataclass
class MotorCmd(IdlStruct, typename="unitree_hg::msg::dds_::MotorCmd_"):
    mode: uint8
    q: float32
    dq: float32
    tau: float32
    kp: float32
    kd: float32
    reserve: uint32


@dataclass
class LowCmd(IdlStruct, typename="unitree_hg::msg::dds_::LowCmd_"):
    mode_pr: uint8
    mode_machine: uint8
    motor_cmd: array[MotorCmd, 35]
    reserve: array[uint32, 4]
    crc: uint32


@dataclass
class IMUState(IdlStruct, typename="unitree_hg::msg::dds_::IMUState_"):
    quaternion: array[float32, 4]
    gyroscope: array[float32, 3]
    accelerometer: array[float32, 3]
    rpy: array[float32, 3]
    temperature: int16


@dataclass
class MotorState(IdlStruct, typename="unitree_hg::msg::dds_::MotorState_"):
    mode: uint8
    q: float32
    dq: float32
    ddq: float32
    tau_est: float32
    temperature: array[int16, 2]
    vol: float32
    sensor: array[uint32, 2]
    motorstate: uint32
    reserve: array[uint32, 4]


@dataclass
class LowState(IdlStruct, typename="unitree_hg::msg::dds_::LowState_"):
    version: array[uint32, 2]
    mode_pr: uint8
    mode_machine: uint8
    tick: uint32
    imu_state: IMUState
    motor_state: array[MotorState, 35]
    wireless_remote: array[uint8, 40]
    reserve: array[uint32, 4]
    crc: uint32


def valid(samples):
    """Data samples only (a writer leaving shows up as an InvalidSample)."""
    return [s for s in samples if type(s).__name__ != "InvalidSample"]


def crc32_core(words):
    """Unitree SDK's crc32_core, written again from its C source."""
    crc = 0xFFFFFFFF
    poly = 0x04C11DB7
    for data in words:
        xbit = 1 << 31
        for _ in range(32):
            if crc & 0x80000000:
                crc = ((crc << 1) & 0xFFFFFFFF) ^ poly
            else:
                crc = (crc << 1) & 0xFFFFFFFF
            if data & xbit:
                crc ^= poly
            xbit >>= 1
    return crc


def lowcmd_crc(c):
    buf = struct.pack("<BB2x", c.mode_pr, c.mode_machine)
    for m in c.motor_cmd:
        buf += struct.pack("<B3x5fI", m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve)
    buf += struct.pack("<4I", *c.reserve)
    return crc32_core(struct.unpack("<250I", buf))


def lowstate_crc(s):
    buf = struct.pack("<2IBB2xI", *s.version, s.mode_pr, s.mode_machine, s.tick)
    i = s.imu_state
    buf += struct.pack("<13fh2x", *i.quaternion, *i.gyroscope, *i.accelerometer, *i.rpy, i.temperature)
    for m in s.motor_state:
        buf += struct.pack("<B3x4f2hf2II4I", m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature,
                           m.vol, *m.sensor, m.motorstate, *m.reserve)
    buf += bytes(s.wireless_remote)
    buf += struct.pack("<4I", *s.reserve)
    return crc32_core(struct.unpack("<522I", buf))


RELIABLE = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)), Policy.History.KeepLast(10))
BEST_EFFORT = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10))
# What robot_state_publisher's latched topics need from a reader that joins late.
LATCHED = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
              Policy.Durability.TransientLocal, Policy.History.KeepLast(1))


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def say(dp, text, repeat):
    w = DataWriter(dp, Topic(dp, "rt/daji/instruction", String), qos=RELIABLE)
    end = time.time() + repeat
    n = 0
    while True:
        w.write(String(data=text))
        n += 1
        if time.time() >= end:
            break
        time.sleep(0.25)
    print(json.dumps({"sent": n}))


def estop(dp):
    w = DataWriter(dp, Topic(dp, "rt/daji/estop", Bool), qos=RELIABLE)
    for _ in range(10):
        w.write(Bool(data=True))
        time.sleep(0.1)
    print(json.dumps({"sent": 10}))


def bad(dp, seconds):
    topic_raw = Topic(dp, "rt/daji/instruction", RawString)
    w_raw = DataWriter(dp, topic_raw, qos=RELIABLE)
    end = time.time() + seconds
    n = 0
    while time.time() < end:
        # CDR string = length incl. NUL + bytes + NUL: as octets, invalid UTF-8.
        w_raw.write(RawString(data=list(b"walk \xff\xfe forward\x00")))
        w_raw.write(RawString(data=list(b"a" * (1 << 20)) + [0]))
        w_raw.write(RawString(data=list(b"wave\x07\x00")))
        # A CDR string without its terminating NUL, and one with a NUL inside it.
        w_raw.write(RawString(data=list(b"walk forward")))
        w_raw.write(RawString(data=list(b"walk\x00forward\x00")))
        n += 5
        time.sleep(0.2)
    print(json.dumps({"sent": n}))


def bad_type(dp, seconds):
    w = DataWriter(dp, Topic(dp, "rt/daji/instruction", Int32), qos=RELIABLE)
    end = time.time() + seconds
    n = 0
    while time.time() < end:
        w.write(Int32(data=7))
        n += 1
        time.sleep(0.2)
    print(json.dumps({"sent": n}))


def listen(dp, seconds, keys=False):
    """Counts what the bridge publishes; with keys, each message's identity (header stamp, or
    the CRC for /lowcmd), in arrival order, to compare with a bag."""
    js = DataReader(dp, Topic(dp, "rt/joint_states", JointState), qos=BEST_EFFORT)
    imu = DataReader(dp, Topic(dp, "rt/imu", Imu), qos=BEST_EFFORT)
    tf = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=BEST_EFFORT)
    cmd = DataReader(dp, Topic(dp, "rt/daji/joint_command", JointState), qos=RELIABLE)
    low = DataReader(dp, Topic(dp, "rt/lowcmd", LowCmd), qos=RELIABLE)
    diag = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=RELIABLE)
    desc = DataReader(dp, Topic(dp, "rt/robot_description", String), qos=LATCHED)
    tf_static = DataReader(dp, Topic(dp, "rt/tf_static", TFMessage), qos=LATCHED)
    out = {"joint_states": 0, "joint_command": 0, "lowcmd": 0, "lowcmd_crc_ok": 0,
           "lowcmd_finite": 0, "diagnostics": 0, "names": [], "diag_names": [], "first_position": None,
           "lowcmd_sample": None, "imu": 0, "tf": 0, "tf_frames": [], "tf_finite": 0,
           "robot_description": 0, "robot_description_meshes": 0, "robot_description_mesh_files": 0,
           "tf_static": 0, "tf_static_frames": []}
    k = {"/joint_states": [], "/imu": [], "/tf": [], "/daji/joint_command": [], "/lowcmd": [],
         "/diagnostics": []}
    end = time.time() + seconds
    while time.time() < end:
        for s in valid(js.take(N=100)):
            out["joint_states"] += 1
            k["/joint_states"].append(stamp_ns(s.header))
            if not out["names"]:
                out["names"] = list(s.name)
                out["first_position"] = list(s.position)
        for s in valid(imu.take(N=100)):
            out["imu"] += 1
            k["/imu"].append(stamp_ns(s.header))
        for m in valid(tf.take(N=100)):
            out["tf"] += 1
            k["/tf"].append(stamp_ns(m.transforms[0].header) if m.transforms else 0)
            if not out["tf_frames"]:
                out["tf_frames"] = sorted({f"{t.header.frame_id}>{t.child_frame_id}" for t in m.transforms})
            if all(math.isfinite(v) for t in m.transforms for v in (
                    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
                    t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                    t.transform.rotation.w)):
                out["tf_finite"] += 1
        for c in valid(cmd.take(N=100)):
            out["joint_command"] += 1
            k["/daji/joint_command"].append(stamp_ns(c.header))
        for c in valid(low.take(N=100)):
            out["lowcmd"] += 1
            k["/lowcmd"].append(c.crc)
            if lowcmd_crc(c) == c.crc:
                out["lowcmd_crc_ok"] += 1
            if all(math.isfinite(m.q) and math.isfinite(m.kp) and math.isfinite(m.kd) for m in c.motor_cmd):
                out["lowcmd_finite"] += 1
            if out["lowcmd_sample"] is None:
                out["lowcmd_sample"] = {"mode_machine": c.mode_machine,
                                        "modes": [m.mode for m in c.motor_cmd],
                                        "q3": c.motor_cmd[3].q, "kp3": c.motor_cmd[3].kp}
        for d in valid(diag.take(N=100)):
            out["diagnostics"] += 1
            k["/diagnostics"].append(stamp_ns(d.header))
            out["diag_names"] = sorted({st.name for st in d.status} | set(out["diag_names"]))
        for d in valid(desc.take(N=10)):
            out["robot_description"] += 1
            out["robot_description_meshes"] = d.data.count("<mesh ")
            # Every mesh is a file:// URI that exists on this machine.
            uris = re.findall(r'filename="([^"]+)"', d.data)
            out["robot_description_mesh_files"] = sum(
                1 for u in uris if u.startswith("file://") and os.path.isfile(u[7:]))
        for m in valid(tf_static.take(N=10)):
            out["tf_static"] += 1
            out["tf_static_frames"] = sorted({f"{t.header.frame_id}>{t.child_frame_id}" for t in m.transforms})
        time.sleep(0.01)
    if keys:
        out["keys"] = k
    print(json.dumps(out))


def robot(dp, seconds):
    """A stand-in G1 motor board: the standing pose, mode_machine 5, 500 Hz; every 50th LowState
    has a broken CRC. Checks each LowCmd it gets."""
    w = DataWriter(dp, Topic(dp, "rt/lowstate", LowState), qos=BEST_EFFORT)
    low = DataReader(dp, Topic(dp, "rt/lowcmd", LowCmd), qos=RELIABLE)
    out = {"lowstate": 0, "bad_crc_sent": 0, "lowcmd": 0, "lowcmd_crc_ok": 0, "mode_machine": [],
           "kp_first": None, "kp_last": None, "kp3_values": [], "kd_last": None, "q3_first": None, "q3_last": None}
    q = [0.0] * 35
    t0 = time.time()
    n = 0
    while time.time() - t0 < seconds:
        ms = [MotorState(mode=1, q=q[i], dq=0.0, ddq=0.0, tau_est=0.0, temperature=[30, 30], vol=24.0,
                         sensor=[0, 0], motorstate=0, reserve=[0, 0, 0, 0]) for i in range(35)]
        imu = IMUState(quaternion=[1.0, 0.0, 0.0, 0.0], gyroscope=[0.0] * 3, accelerometer=[0.0, 0.0, 9.81],
                       rpy=[0.0] * 3, temperature=35)
        s = LowState(version=[1, 0], mode_pr=0, mode_machine=5, tick=n, imu_state=imu, motor_state=ms,
                     wireless_remote=[0] * 40, reserve=[0] * 4, crc=0)
        s.crc = lowstate_crc(s)
        if n % 50 == 49:
            s.crc ^= 1
            out["bad_crc_sent"] += 1
        w.write(s)
        out["lowstate"] += 1
        n += 1
        for c in valid(low.take(N=100)):
            out["lowcmd"] += 1
            if lowcmd_crc(c) == c.crc:
                out["lowcmd_crc_ok"] += 1
            if c.mode_machine not in out["mode_machine"]:
                out["mode_machine"].append(c.mode_machine)
            if out["kp_first"] is None:
                out["kp_first"] = c.motor_cmd[3].kp
                out["q3_first"] = c.motor_cmd[3].q
            out["kp_last"] = c.motor_cmd[3].kp
            kp = round(float(c.motor_cmd[3].kp), 3)
            if kp not in out["kp3_values"]:
                out["kp3_values"].append(kp)
            out["kd_last"] = c.motor_cmd[3].kd
            out["q3_last"] = c.motor_cmd[3].q
            # The motors follow the command (a crude plant: enough for a ramp).
            for i in range(29):
                q[i] += 0.2 * (c.motor_cmd[i].q - q[i]) if c.motor_cmd[i].kp > 0 else 0.0
        time.sleep(0.002)
    print(json.dumps(out))


def main():
    mode = sys.argv[1]
    dp = DomainParticipant(int(__import__("os").environ.get("ROS_DOMAIN_ID", "0")))
    if mode == "say":
        rep = float(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 2.0
        say(dp, sys.argv[2], rep)
    elif mode == "listen":
        listen(dp, float(sys.argv[2]), "--keys" in sys.argv[3:])
    elif mode == "bad":
        bad(dp, float(sys.argv[2]))
    elif mode == "bad-type":
        bad_type(dp, float(sys.argv[2]))
    elif mode == "robot":
        robot(dp, float(sys.argv[2]))
    elif mode == "estop":
        estop(dp)
    else:
        sys.exit(f"unknown mode {mode}")


if __name__ == "__main__":
    main()
