#!/usr/bin/env python3
"""Independent cross-check of the Rust J1939 codec against ipc-schema/can/excavator-j1939.dbc.

Reads JSON from stdin: {"dbc": PATH, "frames": [{"id": 29-BIT ID, "data": [bytes], "name":
MESSAGE or null, "signals": {NAME: physical value} or null}]} and, for each frame:
 - finds its DBC message the way a J1939 tool does: by the PGN in the id (cantools' own
   j1939.frame_id_unpack), and among messages of one PGN (the command and the reply share
   Proprietary A) by the source address, then the destination (the CxD's address may move);
 - decodes the bytes with cantools (scaled, no choices);
 - when signals are given, encodes them with cantools and, for a message with a Crc signal,
   computes the CRC-8/SAE-J1850 with the `crc` package over the PGN (3 bytes, little-endian),
   the source address and bytes 1-7, into byte 0.
Writes JSON to stdout: [{"name": MESSAGE, "decoded": {...}, "encoded": [bytes] or null}].
A frame no DBC message matches is an error (exit 1, naming it).
"""
import json
import sys

import cantools
from cantools.j1939 import frame_id_unpack
from crc import Calculator, Crc8


def pgn_of(u):
    pf = u.pdu_format
    ps = 0 if pf < 240 else u.pdu_specific
    return (u.reserved << 17) | (u.data_page << 16) | (pf << 8) | ps


def unpack(frame_id):
    u = frame_id_unpack(frame_id)
    da = u.pdu_specific if u.pdu_format < 240 else 0xFF
    return pgn_of(u), u.source_address, da


req = json.load(sys.stdin)
db = cantools.database.load_file(req["dbc"], strict=True)
by_pgn = {}
for m in db.messages:
    pgn, sa, da = unpack(m.frame_id)
    by_pgn.setdefault(pgn, []).append((m, sa, da))
calc = Calculator(Crc8.SAEJ1850)
out = []
for f in req["frames"]:
    pgn, sa, da = unpack(f["id"])
    cands = by_pgn.get(pgn, [])
    if not cands:
        raise SystemExit(f"id {f['id']:#010x} (PGN {pgn:#06x}): no message of excavator-j1939.dbc has this PGN")
    best = max(cands, key=lambda c: (c[1] == sa) * 2 + (c[2] == da))
    msg = best[0]
    if f.get("name") and msg.name != f["name"]:
        raise SystemExit(f"id {f['id']:#010x} is {msg.name} in the DBC, {f['name']} in Rust")
    data = bytes(f["data"])
    decoded = msg.decode(data, decode_choices=False, scaling=True)
    encoded = None
    if f.get("signals") is not None:
        signals = dict(f["signals"])
        has_crc = any(s.name == "Crc" for s in msg.signals)
        if has_crc:
            signals["Crc"] = 0
        enc = bytearray(msg.encode(signals, scaling=True, strict=True))
        if has_crc:
            enc[0] = calc.checksum(bytes([pgn & 0xFF, (pgn >> 8) & 0xFF, pgn >> 16, sa]) + bytes(enc[1:8]))
        encoded = list(enc)
    out.append({"name": msg.name, "decoded": {k: float(v) for k, v in decoded.items()}, "encoded": encoded})
json.dump(out, sys.stdout)
