#!/usr/bin/env bash
# One invocation, two measurements: lock-step N agents on one host, then the same N split in
# half over two namespaced hosts (two-hosts.sh), hub bridge on host a. Prints both ticks, the
# p50 ratio, the largest position difference and the hub's relay counts. Needs root and a
# release build.   usage: bench-two-hosts.sh [N] [T_FINAL]
set -euo pipefail
N=${1:-100}
TF=${2:-0.5}
HERE=$(cd "$(dirname "$0")" && pwd)
S=$HERE/two-hosts.sh
B=${RINGSWARM_BIN_DIR:-$HERE/../../target/release}
O=$(mktemp -d /tmp/rsh-bench.XXXXXX)
T=$($S up)
trap '$S down $T; rm -rf $O' EXIT
SETS=(--set "plant.t_final=$TF" --set runtime.deadline_ms=4000)
$S exec "$T" a "$B/ringswarm" run --quiet --agents "$N" "${SETS[@]}" --out "$O/one" >"$O/one.log" 2>&1
$S exec "$T" a "$B/ringswarm" run --quiet --agents "$N" "${SETS[@]}" \
    --listen quic/10.77.0.1:7447 --remote-agents "$((N / 2))..$N" --out "$O/split/a" >"$O/a.log" 2>&1 &
AP=$!
for _ in $(seq 1 200); do [ -f "$O/split/a/credentials" ] && break; sleep 0.1; done
$S exec "$T" b "$B/ringswarm" host --connect quic/10.77.0.1:7447 \
    --credentials "$O/split/a/credentials" --out "$O/split/b" >"$O/b.log" 2>&1
wait $AP
python3 - "$O" <<'PY'
import json, sys
o = sys.argv[1]
one = json.load(open(f"{o}/one/summary.json"))
sp = json.load(open(f"{o}/split/a/summary.json"))
for name, r in (("one host", one), ("two hosts", sp)):
    t = r["tick_ms"]
    print(f"{name:10} ticks {r['ticks']}  tick p50 {t['p50']:.3f} ms  p99 {t['p99']:.3f} ms  wall {r['wall_s']:.2f} s")
print(f"p50 ratio  {sp['tick_ms']['p50'] / one['tick_ms']['p50']:.2f}")
print("max |dx|  ", max(abs(p[1] - q[1]) for p, q in zip(one["final_positions"], sp["final_positions"])))
print("relay     ", json.load(open(f"{o}/split/a/hosts.json"))["hosts"][1]["relay"])
PY
