#!/usr/bin/env python3
"""Independent reference for the unitree_hg LowCmd CRC: packs the C struct with the standard
library's struct module (natural alignment, as the SDK's `LowCmd` in motor_crc_hg.h) and runs
the SDK's crc32_core loop. Reads a LowCmd as JSON on stdin, prints the CRC in decimal."""
import json
import struct
import sys

m = json.load(sys.stdin)
buf = struct.pack("<BB2x", m["mode_pr"], m["mode_machine"])
for c in m["motor_cmd"]:
    buf += struct.pack("<B3x5fI", c["mode"], c["q"], c["dq"], c["tau"], c["kp"], c["kd"], c["reserve"])
buf += struct.pack("<4I", *m["reserve"])
assert len(buf) == 1000, len(buf)
words = struct.unpack("<250I", buf)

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
