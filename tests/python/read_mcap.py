"""Independent reader of a recorder MCAP file (tests/tests/recorder_mcap.rs runs it).

Reads the file with Foxglove's Python `mcap` package (chunk and data CRCs validated), and per
raw payload channel checks every message's own CRC-32 (the payload's e2e header: CRC-32/ISO-HDLC
over bytes 4..end, which is zlib's crc32) and its producer's sequence numbers (contiguous per
source: a gap is a message published and not recorded). Prints JSON:
{"topics": {topic: {"count", "schema", "encoding", "bad_crc", "streams": {source: {"first",
"last", "count", "gaps"}}}}, "summary_counts": {topic: count}, "can_frames": n}.
"""
import json
import struct
import sys
import zlib

from mcap.reader import make_reader

RAW = "x-exc-repr-c"
CAN = "x-exc-can-frame"


def main(path):
    topics = {}
    can_frames = 0
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(
                channel.topic,
                {
                    "count": 0,
                    "schema": schema.name if schema else None,
                    "encoding": channel.message_encoding,
                    "bad_crc": 0,
                    "streams": {},
                },
            )
            t["count"] += 1
            data = message.data
            if channel.message_encoding == CAN:
                if len(data) != 12:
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
    main(sys.argv[1])
