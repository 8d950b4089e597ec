#!/usr/bin/env python3
"""Independent reference for the unitree_hg LowCmd and LowState CRCs: packs the C struct with the
standard library's struct module (natural alignment, as the SDK's `LowCmd` in motor_crc_hg.h and
the generated `LowState_`) and runs the SDK's crc32_core loop over every word before `crc`.
Reads a LowCmd or LowState (has "motor_state") as JSON on stdin, prints the CRC in decimal."""
import json
import struct
import sys

m = json.load(sys.stdin)
if "motor_state" in m:
    buf = struct.pack("<2IBB2xI", *m["version"], m["mode_pr"], m["mode_machine"], m["tick"])
    i = m["imu_state"]
    buf += struct.pack("<13fh2x", *i["quaternion"], *i["gyroscope"], *i["accelerometer"], *i["rpy"], i["temperature"])
    for s in m["motor_state"]:
        buf += struct.pack("<B3x4f2hf2II4I", s["mode"], s["q"], s["dq"], s["ddq"], s["tau_est"],
                           *s["temperature"], s["vol"], *s["sensor"], s["motorstate"], *s["reserve"])
    buf += bytes(m["wireless_remote"])
    buf += struct.pack("<4I", *m["reserve"])
    assert len(buf) == 2088, len(buf)  # sizeof(LowState_) = 2092 with the crc
else:
    buf = struct.pack("<BB2x", m["mode_pr"], m["mode_machine"])
    for c in m["motor_cmd"]:
        buf += struct.pack("<B3x5fI", c["mode"], c["q"], c["dq"], c["tau"], c["kp"], c["kd"], c["reserve"])
    buf += struct.pack("<4I", *m["reserve"])
    assert len(buf) == 1000, len(buf)
words = struct.unpack("<%dI" % (len(buf) // 4), buf)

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
print(crc)
