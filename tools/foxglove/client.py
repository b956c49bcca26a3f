"""A Foxglove WebSocket protocol client (v1), written from the
protocol's specification (github.com/foxglove/ws-protocol, docs/spec.md) with the
`websockets` package, independent of teleimp and of the foxglove crate.

It offers the subprotocols foxglove.sdk.v1 (the name the foxglove SDK's server
negotiates since it took the protocol over) and foxglove.websocket.v1 (the original name,
same messages), reads serverInfo and the
advertised channels, subscribes to --topics, and decodes every binary Message Data frame
(opcode 0x01: u32 subscription id, u64 log time ns, then the message) with
mcap-ros2-support's decoder built from the channel's advertised ros2msg schema (JSON
channels are parsed; protobuf ones, foxglove's own message types, only counted). Each
message becomes one JSON line in --out: {"topic", "log_time", "seq", "fields": {...}} with
the header's seq and every top-level field other than the header (arrays as lists,
floats as exact decimal strings).

With --garbage it first sends what a broken client might: text that is not JSON, JSON of
an unknown op, a subscription to a channel that does not exist, binary junk. With --stall
it subscribes and then stops reading for --seconds (a client that hangs: its socket
buffers fill), and leaves without a close.

Usage: client.py --url URL --topics T1,T2 [--seconds 30] [--out FILE] [--garbage] [--stall]
Prints a JSON summary (messages per topic, channels advertised) at the end.
"""

import argparse
import asyncio
import json
import struct
import sys
import time

import websockets
from mcap_ros2._dynamic import generate_dynamic


def plain(value):
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    """JSON-ready: floats as their shortest exact decimal string (repr), so that a reader
    parsing them with a correctly rounding parser gets the very same double."""
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "__slots__"):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, float):
        return repr(value)
    return value


async def run(a):
    topics = a.topics.split(",")
    counts = {t: 0 for t in topics}
    advertised = {}
    subscriptions = {}
    decoders = {}
    out = open(a.out, "w") if a.out else None
    async with websockets.connect(a.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None) as ws:
        if a.garbage:
            await ws.send("this is not json {")
            await ws.send(json.dumps({"op": "fly", "to": "moon"}))
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 999, "channelId": 123456}]}))
            await ws.send(b"\xff\x00\x13\x37" * 8)
        deadline = None
        next_id = 1
        while True:
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                message = await asyncio.wait_for(ws.recv(), timeout=timeout if timeout is not None else 10.0)
            except asyncio.TimeoutError:
                if deadline is None:
                    sys.exit("no advertisement within 10 s")
                break
            if isinstance(message, str):
                m = json.loads(message)
                if m.get("op") == "advertise":
                    wanted = []
                    for ch in m["channels"]:
                        advertised[ch["topic"]] = ch
                        if ch["topic"] in topics and ch["topic"] not in subscriptions.values():
                            sid = next_id
                            next_id += 1
                            subscriptions[sid] = ch["topic"]
                            if ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg":
                                decoders[sid] = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
                            elif ch["encoding"] == "json":
                                decoders[sid] = lambda b: json.loads(bytes(b))
                            else:  # protobuf (foxglove.*): counted, not decoded
                                decoders[sid] = lambda b: None
                            wanted.append({"id": sid, "channelId": ch["id"]})
                    if wanted:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                    if deadline is None and len(subscriptions) == len(topics):
                        deadline = time.monotonic() + a.seconds
                        if a.stall:
                            time.sleep(a.seconds)  # blocks the event loop: nothing is read
                            print(json.dumps({"stalled_s": a.seconds}), flush=True)
                            import os
                            os._exit(0)
                continue
            if message[0] != 0x01:
                continue
            sid, log_time = struct.unpack_from("<IQ", message, 1)
            if sid not in decoders:
                continue
            msg = decoders[sid](message[13:])
            topic = subscriptions[sid]
            counts[topic] += 1
            if isinstance(msg, dict) or msg is None:
                record = {"topic": topic, "log_time": log_time, "seq": None, "fields": plain(msg or {})}
            else:
                fields = {k: plain(getattr(msg, k)) for k in msg.__slots__ if k != "header"}
                record = {"topic": topic, "log_time": log_time, "seq": msg.header.seq, "fields": fields}
            if out:
                out.write(json.dumps(record) + "\n")
    if out:
        out.close()
    print(json.dumps({"messages": counts, "advertised": sorted(advertised)}), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("--topics", required=True)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--garbage", action="store_true")
    ap.add_argument("--stall", action="store_true")
    asyncio.run(run(ap.parse_args()))


if __name__ == "__main__":
    main()
