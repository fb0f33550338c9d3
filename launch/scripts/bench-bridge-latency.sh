#!/usr/bin/env bash
# The bridge's one-hop cost, measured in one free-running run: N agents, half on each of two
# namespaced hosts (two-hosts.sh). Every agent stamps how old the world's tick is when it uses
# it (publish → use, µs): the coordinator's host's agents get it over iceoryx2 only, the other
# host's through hub bridge → Zenoh/TLS → remote bridge → iceoryx2. Prints both percentile
# rows (200 samples per agent) and their ratio. Needs root and a release build.
#   usage: bench-bridge-latency.sh [N] [T_FINAL] [RATE_HZ]
set -euo pipefail
N=${1:-100}
TF=${2:-4}
HZ=${3:-200}
HERE=$(cd "$(dirname "$0")" && pwd)
S=$HERE/two-hosts.sh
B=${RINGSWARM_BIN_DIR:-$HERE/../../target/release}
O=$(mktemp -d /tmp/rsh-lat.XXXXXX)
T=$($S up)
trap '$S down $T; [ -n "${KEEP:-}" ] || rm -rf $O' EXIT
$S exec "$T" a "$B/ringswarm" run --quiet --agents "$N" --sync free \
    --set "plant.t_final=$TF" --set "runtime.rate_hz=$HZ" \
    --listen quic/10.77.0.1:7447 --remote-agents "$((N / 2))..$N" --out "$O/a" >"$O/a.log" 2>&1 &
AP=$!
for _ in $(seq 1 200); do [ -f "$O/a/credentials" ] && break; sleep 0.1; done
$S exec "$T" b "$B/ringswarm" host --connect quic/10.77.0.1:7447 \
    --credentials "$O/a/credentials" --out "$O/b" >"$O/b.log" 2>&1
wait $AP || { cat "$O/a.log" "$O/b.log" >&2; exit 1; }
python3 - "$O" <<'PY'
import json, sys
o = sys.argv[1]
s = json.load(open(f"{o}/a/summary.json"))
f = s["free"]
loc, rem = f["latency_us_local"], f["latency_us_remote"]
print(f"agents {s['agents']}  world {f['world_rate_hz']:.1f} Hz  ticks {s['ticks']}  final KL {s['final_kl']:.4f}")
print("| path | samples | p50 µs | p99 µs | p99.9 µs | max µs |")
print("|---|---|---|---|---|---|")
for name, r in (("iceoryx2, one host", loc), ("over the bridge", rem)):
    print(f"| {name} | {r['samples']} | {r['p50']:.0f} | {r['p99']:.0f} | {r['p999']:.0f} | {r['max']:.0f} |")
print(f"| ratio bridge / one host | | {rem['p50'] / loc['p50']:.2f} | {rem['p99'] / loc['p99']:.2f} | {rem['p999'] / loc['p999']:.2f} | |")
print("remote agents", json.dumps(s["remote_agents"]))
PY
