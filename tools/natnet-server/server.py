"""A NatNet 4.1 unicast server for tests: plays OptiTrack Motive on loopback.

Written from the NatNet SDK's packet description (its PacketClient sample and
NatNetTypes.h: little-endian, packed), with the standard library only, and independent of
teleimp's Rust decoder. It answers NAT_CONNECT with NAT_SERVERINFO and
NAT_REQUEST_MODELDEF with NAT_MODELDEF (a marker set "arm", the rigid bodies WRIST and
"table"), and streams NAT_FRAMEOFDATA at --rate from its data socket to the socket that
connected, while keep-alives come (3 s without one ends the stream).

The scene, Motive's frame (right-handed, Y up, metres): the wrist body (id 3) moves on a
scripted path (a Lissajous figure and a slow turn about Y), untracked during --dropout;
the elbow and shoulder are labelled markers 3:1 and 3:2; the table (id 7) stands still;
a skeleton with one bone, an asset and a device are in every frame, for the client to
step over. Every value is rounded to float32 before it is sent, and each frame is logged
(JSON lines in --log) with exactly the values sent.

Usage: server.py [--port 0] [--rate 200] [--seconds 30] [--dropout START:LEN]
                 [--log FILE] [--version 4.1] [--body-name wrist]
                 [--garbage EVERY] (also sends a malformed datagram every EVERY frames)
                 [--renumber-at S] (frame numbers start over at 1 after S s, as when
                 Motive restarts)
The first line on stdout is "listening PORT"; a summary goes to stderr at the end.
"""

import argparse
import json
import math
import socket
import struct
import sys
import time

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_FRAMEOFDATA = 7
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
CLOCK_HZ = 10_000_000
WRIST_ID = 3
TABLE_ID = 7
ELBOW = (3 << 16) | 1
SHOULDER = (3 << 16) | 2


def f32(x):
    """x as the float32 the wire carries."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def packet(message, payload):
    return struct.pack("<HH", message, len(payload)) + payload


def cstr(s):
    return s.encode() + b"\0"


def sized(count, entries, version):
    """A frame section: its count, the 4.1 byte count of its entries, the entries."""
    out = struct.pack("<i", count)
    if version >= (4, 1):
        out += struct.pack("<i", len(entries))
    return out + entries


def server_info(version):
    name = b"teleimp-natnet-test-server".ljust(256, b"\0")
    return packet(
        NAT_SERVERINFO,
        name
        + bytes([3, 1, 0, 0])
        + bytes([version[0], version[1], 0, 0])
        + struct.pack("<QH", CLOCK_HZ, 1511)
        + bytes([0, 239, 255, 42, 99]),
    )


def rigid_body_description(name, body_id, markers, version):
    d = cstr(name) + struct.pack("<ii3f", body_id, -1, 0.0, 0.0, 0.0)
    d += struct.pack("<i", len(markers))
    d += b"".join(struct.pack("<3f", 0.01 * k, 0.0, 0.0) for k in range(len(markers)))
    d += b"".join(struct.pack("<i", 0) for _ in markers)
    d += b"".join(cstr(m) for m in markers)
    return d


def description(kind, body, version):
    out = struct.pack("<i", kind)
    if version >= (4, 1):
        out += struct.pack("<i", len(body))
    return out + body


def model_def(body_name, version):
    arm = cstr("arm") + struct.pack("<i", 2) + cstr("elbow") + cstr("shoulder")
    descriptions = [
        description(0, arm, version),
        description(1, rigid_body_description(body_name, WRIST_ID, ["w1", "w2", "w3"], version), version),
        description(1, rigid_body_description("table", TABLE_ID, ["t1", "t2", "t3", "t4"], version), version),
        description(4, struct.pack("<i", 2) + cstr("emg") + cstr("SN-1") + struct.pack("<iii", 0, 0, 1) + cstr("ch1"), version),
    ]
    return packet(NAT_MODELDEF, struct.pack("<i", len(descriptions)) + b"".join(descriptions))


def wrist(t):
    """The scripted wrist pose at t s: position (m) and unit quaternion (x, y, z, w)."""
    p = [
        0.30 + 0.10 * math.sin(2 * math.pi * 0.5 * t),
        1.10 + 0.05 * math.sin(2 * math.pi * 0.3 * t),
        0.20 * math.cos(2 * math.pi * 0.4 * t),
    ]
    angle = 0.6 * math.sin(2 * math.pi * 0.2 * t)
    axis = [0.3, 0.9, 0.3166]
    n = math.sqrt(sum(a * a for a in axis))
    s = math.sin(angle / 2) / n
    q = [axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2)]
    return [f32(x) for x in p], [f32(x) for x in q]


def rigid_body(body_id, p, q, tracked):
    return struct.pack("<i3f4ffh", body_id, *p, *q, f32(0.0004), 1 if tracked else 0)


def marker(marker_id, p, occluded):
    return struct.pack("<i3ffhf", marker_id, *p, f32(0.014), 0x01 if occluded else 0x04, f32(0.0002))


def frame(number, t, tracked, version, mid_ticks):
    p, q = wrist(t)
    elbow = [f32(p[0] - 0.25), f32(p[1] + 0.05), f32(p[2] + 0.02)]
    shoulder = [f32(0.05), f32(1.45), f32(0.30)]
    f = struct.pack("<i", number)
    arm_set = cstr("arm") + struct.pack("<i", 2) + struct.pack("<6f", *elbow, *shoulder)
    f += sized(1, arm_set, version)
    f += sized(1, struct.pack("<3f", 1.0, 0.0, 2.0), version)
    bodies = rigid_body(TABLE_ID, [f32(1.0), f32(0.7), f32(0.0)], [0.0, 0.0, 0.0, 1.0], True)
    bodies += rigid_body(WRIST_ID, p, q, tracked)
    f += sized(2, bodies, version)
    bone = rigid_body((1 << 16) | 1, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], True)
    f += sized(1, struct.pack("<ii", 1, 1) + bone, version)
    if version >= (4, 1):
        asset = struct.pack("<iii", 5, 0, 1) + marker((5 << 16) | 1, [0.0, 0.0, 0.0], False)
        f += sized(1, asset, version)
    markers = marker(ELBOW, elbow, not tracked) + marker(SHOULDER, shoulder, False)
    f += sized(2, markers, version)
    f += sized(0, b"", version)
    device = struct.pack("<iii", 2, 1, 2) + struct.pack("<2f", 0.5, -0.5)
    f += sized(1, device, version)
    transmit = time.monotonic_ns() // 100
    f += struct.pack("<IIdQQQ", 0, 0, t, mid_ticks, mid_ticks + 10_000, transmit)
    if version >= (4, 1):
        f += struct.pack("<II", 0, 0)
    f += struct.pack("<hi", 0, 0)
    record = {"frame": number, "t": t, "tracked": tracked, "p": p, "q": q,
              "elbow": elbow, "shoulder": shoulder, "mid_ns": mid_ticks * 100}
    return packet(NAT_FRAMEOFDATA, f), record


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--dropout", default=None, help="START:LEN, s of streaming time")
    ap.add_argument("--log", default=None)
    ap.add_argument("--version", default="4.1")
    ap.add_argument("--body-name", default="wrist")
    ap.add_argument("--garbage", type=int, default=0)
    ap.add_argument("--renumber-at", type=float, default=None)
    a = ap.parse_args()
    version = tuple(int(x) for x in a.version.split("."))
    dropout = None
    if a.dropout:
        start, length = (float(x) for x in a.dropout.split(":"))
        dropout = (start, start + length)

    command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    command.bind(("127.0.0.1", a.port))
    data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    data.bind(("127.0.0.1", 0))
    command.setblocking(False)
    print(f"listening {command.getsockname()[1]}", flush=True)
    log = open(a.log, "w") if a.log else None

    client = None
    last_keep_alive = 0.0
    start = None
    sent = untracked = garbage = connects = 0
    period = 1.0 / a.rate
    next_frame = None
    while True:
        now = time.monotonic()
        # Commands: everything waiting on the command socket.
        while True:
            try:
                datagram, sender = command.recvfrom(65535)
            except BlockingIOError:
                break
            if len(datagram) < 4:
                continue
            message, size = struct.unpack_from("<HH", datagram)
            if message == NAT_CONNECT:
                client, last_keep_alive = sender, now
                connects += 1
                command.sendto(server_info(version), sender)
            elif message == NAT_REQUEST_MODELDEF:
                command.sendto(model_def(a.body_name, version), sender)
            elif message == NAT_KEEPALIVE and sender == client:
                last_keep_alive = now
            elif message == NAT_DISCONNECT and sender == client:
                client = None
        if client is not None and now - last_keep_alive > 3.0:
            client = None
        if client is not None and start is None:
            start = now
            next_frame = now
        if start is not None and now - start >= a.seconds:
            break
        if client is not None and next_frame is not None and now >= next_frame:
            t = sent * period
            tracked = not (dropout and dropout[0] <= t < dropout[1])
            mid = (time.monotonic_ns() - 2_000_000) // 100
            number = sent + 1
            if a.renumber_at is not None and t >= a.renumber_at:
                number -= int(a.renumber_at * a.rate)
            datagram, record = frame(number, t, tracked, version, mid)
            data.sendto(datagram, client)
            sent += 1
            untracked += not tracked
            if log:
                log.write(json.dumps(record) + "\n")
            if a.garbage and sent % a.garbage == 0:
                data.sendto(datagram[: len(datagram) // 2], client)
                data.sendto(struct.pack("<HH", NAT_FRAMEOFDATA, 60000) + b"\1\2\3", client)
                garbage += 2
            next_frame += period
        wake = next_frame if next_frame is not None else now + 0.005
        time.sleep(max(0.0, min(wake - time.monotonic(), 0.005)))
    if log:
        log.close()
    print(json.dumps({"frames": sent, "untracked": untracked, "garbage": garbage,
                      "connects": connects}), file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
