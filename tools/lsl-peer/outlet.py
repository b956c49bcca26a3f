"""An EMG amplifier's Lab Streaming Layer outlet, played by pylsl (PyPI, with the liblsl of
its wheel): the test peer of emg-acquisition --source lsl, independent of teleimp.

It reads a CSV of raw EMG (header time_s,emg1,...,emgN; teleimp_replay's EMG layout),
creates an outlet (name, type, channel count, nominal rate, double64), waits for an inlet,
then pushes the rows in real time, two samples per millisecond, each with the timestamp
t0 + time_s on pylsl's local_clock (the LSL clock). The LSL configuration comes from
$LSLAPICFG (the tests point it at a loopback-only file with their own SessionID).

Usage: outlet.py --file EMG.csv [--name TestEMG] [--type EMG] [--rate 2000]
                 [--channels N (advertise N channels; the file's are cut or padded)]
                 [--wait 20 (s for an inlet)] [--linger 1 (s after the last sample)]
Prints "waiting" once the outlet exists, then a JSON summary when it is done.
"""

import argparse
import csv
import json
import sys
import time

import pylsl


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--file", required=True)
    ap.add_argument("--name", default="TestEMG")
    ap.add_argument("--type", default="EMG")
    ap.add_argument("--rate", type=float, default=2000.0)
    ap.add_argument("--channels", type=int, default=None)
    ap.add_argument("--wait", type=float, default=20.0)
    ap.add_argument("--linger", type=float, default=1.0)
    a = ap.parse_args()

    with open(a.file) as f:
        reader = csv.reader(row for row in f if not row.startswith("#"))
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader if row]
    n_file = len(header) - 1
    channels = a.channels or n_file
    info = pylsl.StreamInfo(a.name, a.type, channels, a.rate, pylsl.cf_double64, "teleimp-test-" + a.name)
    outlet = pylsl.StreamOutlet(info, chunk_size=2, max_buffered=360)
    print("waiting", flush=True)
    if not outlet.wait_for_consumers(a.wait):
        print(json.dumps({"samples": 0, "error": "no inlet"}), flush=True)
        sys.exit(1)
    t0 = pylsl.local_clock() + 0.01
    start = time.monotonic() + 0.01
    sent = 0
    for k, row in enumerate(rows):
        values = (row[1:] + [0.0] * channels)[:channels]
        due = start + row[0] - rows[0][0]
        # Never before its timestamp (a real amplifier stamps what it has measured).
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        outlet.push_sample(values, t0 + row[0] - rows[0][0])
        sent += 1
    time.sleep(a.linger)
    print(json.dumps({"samples": sent, "t0": t0}), flush=True)


if __name__ == "__main__":
    main()
