"""A Foxglove WebSocket client (tests/tests/foxglove_live.rs runs it), written from the protocol's
specification (github.com/foxglove/ws-protocol, v1), not from the server's code: connects
offering the protocol's subprotocol names (`foxglove.sdk.v1`, which the Foxglove SDK's server
speaks, and the older `foxglove.websocket.v1`), reads the serverInfo and advertise messages, subscribes
to one topic and decodes the first message data frame (opcode 1: u32 subscription id, u64
timestamp, payload) as JSON.

Usage: foxglove_client.py ws://HOST:PORT TOPIC [TIMEOUT_S]. Prints JSON:
{"subprotocol", "server_info", "topics": [...], "schemas": {topic: name}, "encodings":
{topic: encoding}, "subscription_id", "timestamp_ns", "message"}.
"""
import asyncio
import json
import struct
import sys

import websockets


async def main(url, topic, timeout_s):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None) as ws:
        server_info = None
        channels = {}
        subscribed = None

        async def step():
            nonlocal server_info, subscribed
            frame = await ws.recv()
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "serverInfo":
                    server_info = msg
                elif msg.get("op") == "advertise":
                    for c in msg["channels"]:
                        channels[c["topic"]] = c
                if subscribed is None and topic in channels:
                    subscribed = 1
                    await ws.send(json.dumps({
                        "op": "subscribe",
                        "subscriptions": [{"id": subscribed, "channelId": channels[topic]["id"]}],
                    }))
                return None
            if frame[0] != 0x01:
                return None
            sub_id, ts = struct.unpack_from("<IQ", frame, 1)
            return sub_id, ts, frame[13:]

        async def run():
            while True:
                got = await step()
                if got is not None and got[0] == subscribed:
                    return got

        sub_id, ts, payload = await asyncio.wait_for(run(), timeout_s)
        json.dump({
            "subprotocol": ws.subprotocol,
            "server_info": server_info,
            "topics": sorted(channels),
            "schemas": {t: c.get("schemaName") for t, c in channels.items()},
            "encodings": {t: c.get("encoding") for t, c in channels.items()},
            "subscription_id": sub_id,
            "timestamp_ns": ts,
            "message": json.loads(payload),
        }, sys.stdout)


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 20.0))
