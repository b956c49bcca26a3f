#!/usr/bin/env bash
# The robot loop on one site against the same loop on the robot site of a graph split over
# two sites, back to back over the same window:
#   1. the default graph (configs/graphs/sim.toml) under its own prefix;
#   2. configs/graphs/operator_site.toml and robot_site.toml under another prefix, linked
#      through tools/link-proxy (--delay-ms, default 20 +- 5 ms each way, TCP);
#   3. the same two sites linked directly (the one-host link delay).
# Each is measured on the robot's side with `teleimp latency --json` (drops to monitor
# mode, late answers, and for the two sites the operator -> robot delay per sample), then
# stopped. Prints one summary line per run; the JSON reports stay in the printed directory.
#
# Usage: tools/two-sites/compare.sh SECONDS [--delay-ms MS] [--jitter-ms MS]
# Builds the release binaries.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
seconds="${1:?usage: tools/two-sites/compare.sh SECONDS [--delay-ms MS] [--jitter-ms MS]}"
shift
delay=20
jitter=5
while [ $# -gt 0 ]; do
    case "$1" in
        --delay-ms) delay="$2"; shift ;;
        --jitter-ms) jitter="$2"; shift ;;
        *) echo "unknown option $1" >&2; exit 2 ;;
    esac
    shift
done
case "$seconds" in
    ''|*[!0-9]*) echo "SECONDS must be a whole number, not '$seconds'" >&2; exit 2 ;;
esac
(cd "$root" && cargo build --release --quiet --bins)
teleimp="$root/target/release/teleimp"
graphs="$root/configs/graphs"
out="$(mktemp -d "${TMPDIR:-/tmp}/teleimp-two-sites.XXXXXX")"
one="ts-one-$$"
two="ts-two-$$"
# The robot site's ports moved so that the proxy sits on its link port (7447 + offset).
offset=1000
operator_offset=1001
pids=()
cleanup() {
    "$teleimp" --prefix "$one" down >/dev/null 2>&1 || true
    "$teleimp" --prefix "$two" --site operator down >/dev/null 2>&1 || true
    "$teleimp" --prefix "$two" --site robot down >/dev/null 2>&1 || true
    for p in "${pids[@]:-}"; do
        [ -n "$p" ] && kill "$p" 2>/dev/null || true
    done
}
trap cleanup EXIT

wait_command() {  # PREFIX [--site S]: until the robot is in command mode (30 s at most)
    for _ in $(seq 150); do
        if "$teleimp" --prefix "$@" status 2>/dev/null | grep -q "^robot-sim .*fri state 2"; then
            sleep 2
            return 0
        fi
        sleep 0.2
    done
    echo "the robot never entered command mode" >&2
    return 1
}

summary() {  # NAME FILE
    python3 - "$1" "$2" <<'PY'
import json, sys
name, path = sys.argv[1], sys.argv[2]
r = json.load(open(path))
line = (f"{name:<22} ticks {r['ticks']:>6}  drops to monitor {r['drops_to_monitor']}  "
        f"late {r['late']}  missing {r['missing']}  overruns {r['overruns']}  "
        f"loop p50 {r['p50_us']:.1f} us p99.9 {r['p99_9_us']:.1f} us")
print(line)
for service, v in (r.get("link") or {}).items():
    t, o = v["transit"], v["origin_to_command"]
    print(f"    {service:<20} {v['samples']:>6} samples: published -> arrived p50 "
          f"{t['p50_us']/1e3:.2f} ms p99 {t['p99_us']/1e3:.2f} ms; origin -> command p50 "
          f"{o['p50_us']/1e3:.2f} ms p99 {o['p99_us']/1e3:.2f} ms; clock round trip "
          f"{v['round_trip_us']/1e3:.2f} ms, offset {v['offset_us']/1e3:+.2f} ms")
PY
}

echo "one site (sim.toml), $seconds s" >&2
"$teleimp" --prefix "$one" up "$graphs/sim.toml" > "$out/one.log" 2>&1 &
pids+=($!)
wait_command "$one"
"$teleimp" --prefix "$one" latency --seconds "$seconds" --json > "$out/one.json"
"$teleimp" --prefix "$one" down >/dev/null

run_two() {  # NAME CONNECT_OFFSET
    "$teleimp" --prefix "$two" up "$graphs/robot_site.toml" --port-offset "$2" \
        > "$out/$1-robot.log" 2>&1 &
    pids+=($!)
    "$teleimp" --prefix "$two" up "$graphs/operator_site.toml" --port-offset "$operator_offset" \
        > "$out/$1-operator.log" 2>&1 &
    pids+=($!)
    wait_command "$two" --site robot
    "$teleimp" --prefix "$two" --site robot latency --seconds "$seconds" --json > "$out/$1.json"
    "$teleimp" --prefix "$two" --site operator down >/dev/null
    "$teleimp" --prefix "$two" --site robot down >/dev/null
}

echo "two sites through the proxy ($delay +- $jitter ms), $seconds s" >&2
# The proxy stands in for the network between two hosts: on CPU 0, away from the robot
# loop's CPU 1 (its loopback TCP traffic is kernel work that no priority defers; on CPU 1 it
# made robot-sim's own wake-ups late 2296 times a minute).
taskset -c 0 python3 "$root/tools/link-proxy/proxy.py" --listen $((7447 + offset)) \
    --target $((7447 + operator_offset)) --delay-ms "$delay" --jitter-ms "$jitter" \
    > "$out/proxy.log" 2>&1 &
proxy=$!
pids+=($proxy)
run_two proxy "$offset"
kill "$proxy"

echo "two sites linked directly, $seconds s" >&2
run_two direct "$operator_offset"

summary "one site" "$out/one.json"
summary "two sites, proxy" "$out/proxy.json"
summary "two sites, direct" "$out/direct.json"
echo "reports: $out"
