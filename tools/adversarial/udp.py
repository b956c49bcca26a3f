#!/usr/bin/env python3
"""Loopback datagrams of a hostile local process, for tools/adversarial/findings.sh.

  udp.py fri-spoof PORT FROM N   capture one real FRI measurement sent to PORT (AF_PACKET
                                 on lo: needs root), send it N times from FROM, print how
                                 many answers came back
  udp.py junk PORT FROM N        send N datagrams of junk to PORT from FROM
  udp.py netft PORT FROM CMD     send one Net F/T RDT request (start, stop, bias) from FROM;
                                 print how many RDT records came back to FROM in 0.5 s

Only loopback addresses (127.0.0.0/8) are accepted.
"""
import socket
import struct
import sys
import time


def loopback(addr):
    if not addr.startswith("127."):
        sys.exit(f"udp.py: {addr} is not a loopback address")
    return addr


def capture(port, timeout=5.0):
    """The payload of the next UDP datagram to `port` on lo."""
    raw = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
    raw.bind(("lo", 0))
    raw.settimeout(timeout)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        frame = raw.recv(65535)
        ip = frame[14:]
        if len(ip) < 20 or ip[9] != 17:  # not UDP
            continue
        ihl = (ip[0] & 0x0F) * 4
        dst = struct.unpack("!H", ip[ihl + 2 : ihl + 4])[0]
        if dst == port:
            return ip[ihl + 8 :]
    sys.exit(f"udp.py: no datagram to port {port} within {timeout} s")


def fri_spoof(port, src, n):
    msr = capture(port)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((loopback(src), 0))
    s.settimeout(0.05)
    answers = 0
    for _ in range(n):
        s.sendto(msr, ("127.0.0.1", port))
        try:
            while True:
                s.recv(65535)
                answers += 1
        except socket.timeout:
            pass
    print(f"{len(msr)}-byte measurement sent {n} times from {src}: {answers} answers")


def junk(port, src, n):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((loopback(src), 0))
    for i in range(n):
        s.sendto(bytes([i % 256]) * 64, ("127.0.0.1", port))
    print(f"{n} junk datagrams sent to {port} from {src}")


def netft(port, src, cmd):
    code = {"start": 2, "stop": 0, "bias": 0x42}[cmd]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((loopback(src), 0))
    s.settimeout(0.5)
    s.sendto(struct.pack("!HHI", 0x1234, code, 0), ("127.0.0.1", port))
    records = 0
    try:
        while True:
            s.recv(65535)
            records += 1
    except socket.timeout:
        pass
    print(f"Net F/T '{cmd}' from {src}: {records} records came back to it")


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    what, port, src, arg = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
    if what == "fri-spoof":
        fri_spoof(port, src, int(arg))
    elif what == "junk":
        junk(port, src, int(arg))
    elif what == "netft":
        netft(port, src, arg)
    else:
        sys.exit(__doc__)
