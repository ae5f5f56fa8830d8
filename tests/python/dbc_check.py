#!/usr/bin/env python3
"""Independent cross-check of the Rust CAN codec against ipc-schema/can/excavator.dbc.

Reads JSON from stdin: {"dbc": PATH, "frames": [{"id": ID, "data": [8 bytes],
"name": MESSAGE, "signals": {NAME: physical value}}]} and for each frame
 - decodes the Rust-encoded bytes with cantools (scaled, no choices),
 - encodes the given physical values with cantools, then computes the CRC-8 SAE J1850
   over (id low, id high, data[1..8]) with the `crc` package and puts it in byte 0.
Writes JSON to stdout: [{"decoded": {...}, "encoded": [8 bytes], "crc": CRC}].
"""
import json
import sys

import cantools
from crc import Calculator, Crc8

req = json.load(sys.stdin)
db = cantools.database.load_file(req["dbc"], strict=True)
calc = Calculator(Crc8.SAEJ1850)
out = []
for f in req["frames"]:
    msg = db.get_message_by_frame_id(f["id"])
    if msg.name != f["name"]:
        raise SystemExit(f"id {f['id']:#x} is {msg.name} in the DBC, {f['name']} in Rust")
    data = bytes(f["data"])
    decoded = msg.decode(data, decode_choices=False, scaling=True)
    signals = dict(f["signals"])
    signals["Crc"] = 0
    enc = bytearray(msg.encode(signals, scaling=True, strict=True))
    crc = calc.checksum(bytes([f["id"] & 0xFF, f["id"] >> 8]) + bytes(enc[1:8]))
    enc[0] = crc
    out.append({"decoded": {k: float(v) for k, v in decoded.items()}, "encoded": list(enc), "crc": crc})
json.dump(out, sys.stdout)
