"""Decode teleimp recordings with rosbags, from the exported teleimp_msgs package.

Usage: rosbags_check.py PACKAGE_DIR FILE.mcap [FILE.mcap ...]

The types come only from PACKAGE_DIR/msg/*.msg (an empty type store, so nothing of the
recording's own embedded schemas is used). Each file is opened with rosbags' rosbag2
reader (MCAP storage); every message is deserialised as its connection's type and
serialised again, which must give the recorded bytes. Prints one JSON line per file:
{"file", "messages", "decoded", "topics": {topic: [type, count]}, "failures": [...]}, and
exits 1 if any message failed or a topic's type is not in the package.
"""

import json
import pathlib
import sys

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def load_package(package_dir):
    package = pathlib.Path(package_dir)
    name = package.name
    store = get_typestore(Stores.EMPTY)
    types = {}
    for msg in sorted((package / "msg").glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"{name}/msg/{msg.stem}"))
    if not types:
        sys.exit(f"{package}: no msg/*.msg files")
    store.register(types)
    return store, set(types)


def check(store, known, path):
    summary = {"file": str(path), "messages": 0, "decoded": 0, "topics": {}, "failures": []}
    with Reader(path) as reader:
        for conn in reader.connections:
            summary["topics"][conn.topic] = [conn.msgtype, 0]
            if conn.msgtype not in known:
                summary["failures"].append(f"{conn.topic}: type {conn.msgtype} not in the package")
        for conn, _timestamp, raw in reader.messages():
            summary["messages"] += 1
            summary["topics"][conn.topic][1] += 1
            if conn.msgtype not in known:
                continue
            try:
                msg = store.deserialize_cdr(raw, conn.msgtype)
                again = bytes(store.serialize_cdr(msg, conn.msgtype))
            except Exception as e:  # every failure is reported, none stops the count
                summary["failures"].append(f"{conn.topic}: {type(e).__name__}: {e}")
                continue
            if again != bytes(raw):
                summary["failures"].append(f"{conn.topic}: re-encoded bytes differ")
                continue
            summary["decoded"] += 1
    summary["failures"] = summary["failures"][:20]
    return summary


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    store, known = load_package(sys.argv[1])
    ok = True
    for path in sys.argv[2:]:
        s = check(store, known, pathlib.Path(path))
        print(json.dumps(s, sort_keys=True))
        ok &= not s["failures"] and s["decoded"] == s["messages"] > 0
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
