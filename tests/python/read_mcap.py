"""Independent reader of a recorder MCAP file (tests/tests/hil_scenarios.rs runs it).

Reads the file with Foxglove's Python `mcap` package (chunk and data CRCs validated), and per
raw payload channel checks every message's own CRC-32 (the payload's e2e header: CRC-32/ISO-HDLC
over bytes 4..end, which is zlib's crc32) and its producer's sequence numbers (contiguous per
source: a gap is a message published and not recorded). JSON messages are checked with
`jsonschema` (every one of a channel with at most CHECKED_PER_CHANNEL, else that many spread
evenly over it: the scene's thousands of statuses take minutes whole): a `foxglove.*` one against Foxglove's own JSON Schema of that name from the npm
package @foxglove/schemas (argument 2: the package's `jsonschema` export as one JSON object,
which scripts/test.sh makes), never the copy the recorder wrote; any other against the schema
record in the file. With the DBC (argument 3), every message of a decoded CAN channel
(`exc.can.<Message>`) is checked against `cantools`' own decoding of the frame's bytes: same
message, same value for every signal (`dbc_mismatch` counts those that differ). Prints JSON:
{"topics": {topic: {"count", "schema", "encoding", "bad_crc", "invalid", "first_error",
"streams": {source: {"first", "last", "count", "gaps"}}}}, "summary_counts": {topic: count},
"can_frames": n}.
"""
import json
import struct
import sys
import zlib

import jsonschema
from mcap.reader import make_reader

RAW = "x-exc-repr-c"
CHECKED_PER_CHANNEL = 400
CAN = "x-exc-can-frame"


def validator(schema):
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    return cls(schema)


def main(path, foxglove_schemas_path=None, dbc_path=None):
    db = None
    if dbc_path:
        import cantools

        db = cantools.database.load_file(dbc_path)
    foxglove = {}
    if foxglove_schemas_path:
        with open(foxglove_schemas_path) as f:
            foxglove = {f"foxglove.{k}": v for k, v in json.load(f).items()}
    validators = {}
    topics = {}
    can_frames = 0
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise SystemExit(f"{path}: no summary with statistics")
        per_channel = summary.statistics.channel_message_counts
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(
                channel.topic,
                {
                    "count": 0,
                    "schema": schema.name if schema else None,
                    "encoding": channel.message_encoding,
                    "bad_crc": 0,
                    "invalid": 0,
                    "first_error": None,
                    "streams": {},
                },
            )
            t["count"] += 1
            data = message.data
            if channel.message_encoding == "json":
                name = schema.name if schema else None
                if db is not None and name and name.startswith("exc.can.") and name != "exc.can.Undecodable":
                    t.setdefault("dbc_checked", 0)
                    t.setdefault("dbc_mismatch", 0)
                    m = json.loads(data)
                    msg = db.get_message_by_frame_id(m["id"])
                    decoded = msg.decode(bytes(m["data"]), decode_choices=False, scaling=True)
                    ok = msg.name == name[len("exc.can."):] and all(
                        abs(float(m.get(k, float("nan"))) - float(v)) < 1e-9 for k, v in decoded.items()
                    )
                    t["dbc_checked"] += 1
                    if not ok:
                        t["dbc_mismatch"] += 1
                        if t["first_error"] is None:
                            t["first_error"] = f"cantools decodes {msg.name} {dict(decoded)}, the channel holds {m}"
                t.setdefault("checked", 0)
                n = per_channel.get(channel.id, 0)
                step = max(1, n // CHECKED_PER_CHANNEL)
                if (t["count"] - 1) % step != 0:
                    continue
                t["checked"] += 1
                name = schema.name if schema else None
                if name not in validators:
                    if name in foxglove:
                        validators[name] = validator(foxglove[name])
                    elif name and name.startswith("foxglove."):
                        raise SystemExit(f"{channel.topic}: no npm schema {name} to check against")
                    else:
                        validators[name] = validator(json.loads(schema.data))
                errors = list(validators[name].iter_errors(json.loads(data)))
                if errors:
                    t["invalid"] += 1
                    if t["first_error"] is None:
                        e = errors[0]
                        t["first_error"] = f"{list(e.absolute_path)}: {e.message[:300]}"
                continue
            if channel.message_encoding == CAN:
                if len(data) != 16:
                    raise SystemExit(f"{channel.topic}: a CAN record of {len(data)} bytes")
                can_frames += 1
                continue
            if channel.message_encoding != RAW:
                continue
            if len(data) < 32:
                raise SystemExit(f"{channel.topic}: a payload of {len(data)} bytes (< header)")
            crc, _version, source, sequence = struct.unpack_from("<IHHQ", data, 0)
            if zlib.crc32(data[4:]) != crc:
                t["bad_crc"] += 1
            s = t["streams"].setdefault(
                str(source), {"first": sequence, "last": sequence, "count": 0, "gaps": 0}
            )
            if s["count"] > 0 and sequence > s["last"] + 1:
                s["gaps"] += sequence - s["last"] - 1
            s["count"] += 1
            s["last"] = sequence
    counts = {}
    if summary is not None and summary.statistics is not None:
        for cid, n in summary.statistics.channel_message_counts.items():
            counts[summary.channels[cid].topic] = n
    json.dump({"topics": topics, "summary_counts": counts, "can_frames": can_frames}, sys.stdout)


if __name__ == "__main__":
    main(
        sys.argv[1],
        sys.argv[2] if len(sys.argv) > 2 else None,
        sys.argv[3] if len(sys.argv) > 3 else None,
    )
