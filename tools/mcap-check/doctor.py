#!/usr/bin/env python3
"""Run `pymcap-cli doctor --format jsonl` on each file, print its findings grouped by code
and its summary, and exit 1 if any file has an error or a warning (see doctor.sh)."""
import collections
import json
import subprocess
import sys


def main():
    if len(sys.argv) < 3:
        sys.exit("usage: doctor.py PYMCAP_CLI FILE.mcap [FILE.mcap ...]")
    cli, files = sys.argv[1], sys.argv[2:]
    bad = False
    for path in files:
        run = subprocess.run([cli, "doctor", "--format", "jsonl", path],
                             capture_output=True, text=True)
        findings = collections.Counter()
        summary = None
        for line in run.stdout.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if rec.get("type") == "finding":
                findings[(rec["severity"], rec["code"])] += 1
            elif rec.get("type") == "summary":
                summary = rec
        for (severity, code), n in sorted(findings.items()):
            print(f"{path}: {severity} {code} x{n}")
        if summary is None:
            print(f"{path}: doctor gave no summary (exit {run.returncode}): {run.stderr.strip()}")
            bad = True
            continue
        print(f"{path}: {summary['errors']} errors, {summary['warnings']} warnings, "
              f"{summary['info']} info, {summary['messages']} messages, "
              f"complete {summary['complete']}")
        bad |= summary["errors"] > 0 or summary["warnings"] > 0 or not summary["complete"]
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
