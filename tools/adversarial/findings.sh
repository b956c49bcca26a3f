#!/usr/bin/env bash
# Reproduces the findings of issue 13 (trust boundaries) against one build, as a hostile
# local process would, on loopback only: run it on the build before and after a change and
# compare what each finding prints.
#
#   tools/adversarial/findings.sh [BIN_DIR]      (default target/release; needs root for
#                                                 the FRI capture, python3, and the default
#                                                 graph's ports 49938/49939/49152 free)
#
# BIN_DIR holds teleimp and the process binaries of the build. Each finding runs the
# default graph (`teleimp up`, embedded) under its own prefix and stops it again, also on
# Ctrl-C or failure. What a finding prints is the observation, not a verdict.
set -uo pipefail
BIN=$(cd "${1:-target/release}" && pwd)
T="$BIN/teleimp"
UDP="$(dirname "$0")/udp.py"
W=$(mktemp -d /tmp/teleimp-findings.XXXXXX)
P="adv$$"
PREFIXES=()
cleanup() {
    for p in "${PREFIXES[@]}"; do
        "$T" --prefix "$p" down --force >/dev/null 2>&1 || "$T" --prefix "$p" down >/dev/null 2>&1
        for pid in $(pids "$p"); do kill -9 "$pid" 2>/dev/null; done
    done
    rm -rf "$W"
}
trap cleanup EXIT INT TERM

# The pids of the processes of graph $1 (TELEIMP_PREFIX in their environment).
pids() {
    grep -l -a -s -F "TELEIMP_PREFIX=$1" /proc/[0-9]*/environ 2>/dev/null |
        sed 's|/proc/\([0-9]*\)/environ|\1|' | grep -v "^$$\$" | sort -n | tr '\n' ' '
}
# Starts the default graph under prefix $1 (more arguments go to `teleimp up`) and waits
# until robot-sim is in command mode (at most 20 s).
up() {
    local p=$1
    shift
    PREFIXES+=("$p")
    "$T" up --prefix "$p" "$@" >"$W/$p.up.log" 2>&1 &
    for _ in $(seq 100); do
        if "$T" --prefix "$p" status 2>/dev/null | grep -q "^robot-sim .*fri state 2"; then
            return 0
        fi
        sleep 0.2
    done
    echo "  (graph $p did not reach command mode; its log:)"
    tail -5 "$W/$p.up.log" | sed 's/^/    /'
}
down() { "$T" --prefix "$1" down >/dev/null 2>&1; sleep 0.5; }
status_of() { "$T" --prefix "$1" status 2>/dev/null | grep "^$2 " | sed 's/  */ /g'; }

echo "== build: $BIN"
echo
echo "== 1. fri-bridge answers any sender? 20 real measurements from 127.0.0.2"
up "$P-1"
python3 "$UDP" fri-spoof 49938 127.0.0.2 20
status_of "$P-1" fri-bridge | grep -o "foreign [0-9]*" | sed 's/^/  fri-bridge counted /'
down "$P-1"

echo
echo "== 2. robot-sim starved by junk? 10 bursts of 100, then 10 000 back to back, from 127.0.0.2 at its FRI port"
up "$P-2"
rs=$(pids "$P-2" | tr ' ' '\n' | while read -r pid; do
    [ -n "$pid" ] && [ "$(cat /proc/"$pid"/comm 2>/dev/null)" = robot-sim ] && echo "$pid"
done | head -1)
port=$(ss -ulpnH | grep "pid=$rs," | awk '{print $4}' | sed 's/.*://' | grep -v '^49152$' | head -1)
echo "  robot-sim pid $rs, its FRI socket's port $port"
robot_view() {
    local line
    line=$(status_of "$P-2" robot-sim)
    echo "$(echo "$line" | grep -o "late [0-9]*"), $(echo "$line" | grep -o "missing [0-9]*"), $(echo "$line" | grep -o "drops to monitor [0-9]*"), $(echo "$line" | grep -o "fri state [0-9]*") (2 = command)$(echo "$line" | grep -o ", fri foreign [0-9]*")"
}
echo "  before: $(robot_view)"
for _ in $(seq 10); do python3 "$UDP" junk "$port" 127.0.0.2 100 >/dev/null; sleep 0.1; done
sleep 0.5
echo "  after the bursts: $(robot_view)"
python3 "$UDP" junk "$port" 127.0.0.2 10000 >/dev/null
sleep 0.5
echo "  after 10 000 more: $(robot_view)"
down "$P-2"

echo
echo "== 3. the simulated Net F/T obeys anyone? StartRealTime from 127.0.0.3"
up "$P-3"
python3 "$UDP" netft 49152 127.0.0.3 start
sleep 1
status_of "$P-3" ft-acquisition | grep -o "STATE.*\|stale [0-9]*\|restarts [0-9]*\|alive \S* \S*" | head -3 | sed 's/^/  ft-acquisition: /'
status_of "$P-3" robot-sim | grep -o "netft foreign [0-9]*" | sed 's/^/  robot-sim counted /'
down "$P-3"

echo
echo "== 4. a second supervisor on a running prefix?"
up "$P-4"
n1=$(pids "$P-4" | wc -w)
"$T" up --prefix "$P-4" >"$W/second.log" 2>&1 &
second=$!
n2=0
for _ in $(seq 80); do
    n=$(pids "$P-4" | wc -w)
    [ "$n" -gt "$n2" ] && n2=$n
    sleep 0.05
done
if kill -0 $second 2>/dev/null; then
    echo "  the second 'teleimp up' still runs after 4 s"
    kill -INT $second 2>/dev/null
    sleep 1
    kill -9 $second 2>/dev/null
else
    wait $second
    echo "  the second 'teleimp up' exited $?: $(grep -m1 -i "already\|cannot\|error" "$W/second.log")"
fi
echo "  processes of the prefix: $n1 before, at most $n2 while the second up ran (4 s)"
down "$P-4"

echo
echo "== 5. two default graphs side by side (second with --port-offset 1000)?"
up "$P-5a"
"$T" up --prefix "$P-5b" --port-offset 1000 >"$W/5b.log" 2>&1 &
PREFIXES+=("$P-5b")
sleep 5
echo "  first: $(status_of "$P-5a" robot-sim | grep -o "fri state [0-9]*")"
echo "  second: $(status_of "$P-5b" robot-sim | grep -o "fri state [0-9]*" || true) $(grep -m1 -i "error\|unexpected\|cannot" "$W/5b.log")"
down "$P-5b"
down "$P-5a"

echo
echo "== 6. unbounded files: a 1 GiB sparse operator file, sigma_0 = 1e308"
truncate -s 1G "$W/huge.toml"
printf 'time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n0,0,0,0,0,0,0,0,0\n' >"$W/e.csv"
/usr/bin/time -f "  %e s, %M kB resident" "$T" estimate --emg "$W/e.csv" --rate 2000 \
    --out "$W/o.csv" --calibration "$W/huge.toml" 2>&1 | sed 's/^/  /' | cut -c1-200
rm -f "$W/huge.toml"
src="$(dirname "$0")/../../configs/operator/sim_operator_1.toml"
sed 's/^sigma_0 = \[[^,]*,/sigma_0 = [1e308,/' "$src" >"$W/absurd.toml"
"$T" estimate --emg "$W/e.csv" --rate 2000 --out "$W/o.csv" --calibration "$W/absurd.toml" \
    >"$W/absurd.out" 2>&1
echo "  sigma_0 = 1e308: exit $?: $(head -c 200 "$W/absurd.out")"

echo
echo "== 7. messages: the recorder on a full disk and on a directory; a swap whose running instance dies"
up "$P-7"
"$T" --prefix "$P-7" record --out /dev/full --seconds 1 2>&1 | tail -1 | sed 's/^/  \/dev\/full: /'
mkdir -p "$W/dir.mcap"
"$T" --prefix "$P-7" record --out "$W/dir.mcap" --seconds 1 2>&1 | tail -1 | sed 's/^/  directory: /'
old=$(status_of "$P-7" stiffness-estimator | awk '{print $2}')
"$T" --prefix "$P-7" swap stiffness-estimator >"$W/swap.out" 2>&1 &
swap=$!
for _ in $(seq 1000); do
    cand=$(pgrep -f "stiffness-estimator.*--standby" | head -1)
    [ -n "$cand" ] && break
    sleep 0.005
done
kill -STOP "$old"
sleep 0.4
kill -9 "$old" 2>/dev/null
wait $swap
echo "  swap exited $?; its timeline:"
sed 's/^/    /' "$W/swap.out" | tail -8
sleep 1.5
echo "  estimator now: $(status_of "$P-7" stiffness-estimator | cut -d' ' -f1-6)"
down "$P-7"

echo
echo "== 8. leftovers after kill -9 of 'teleimp up'"
up "$P-8"
kill -9 "$(pgrep -f "teleimp up --prefix $P-8" | head -1)"
for pid in $(pids "$P-8"); do kill -9 "$pid" 2>/dev/null; done
sleep 0.5
echo "  /dev/shm after the kill: $(ls /dev/shm | grep -c "$P-8") files ($(ls -l /dev/shm | grep "$P-8" | grep -c -- '-rw-rw-rw-') world-writable)"
"$T" --prefix "$P-8" down --force >"$W/force.log" 2>&1 || "$T" --prefix "$P-8" down >"$W/force.log" 2>&1
echo "  'teleimp down --force' (or plain 'down' where there is none): $(head -c 160 "$W/force.log" | tr '\n' ' ')"
echo "  /dev/shm after it: $(ls /dev/shm | grep -c "$P-8") files"
up "$P-8"
echo "  the next 'teleimp up': $(grep -m1 -i "leftover\|dead node" "$W/$P-8.up.log" || echo "(says nothing of leftovers)")"
down "$P-8"
echo "  /dev/shm after the next up and down: $(ls /dev/shm | grep -c "$P-8") files"
