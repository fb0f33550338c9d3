#!/usr/bin/env bash
# One-hop latency over the bridge, with its baselines, in one invocation, on two
# namespaced hosts (two-hosts.sh: host a = 10.77.0.1, host b = 10.77.0.2, each its own
# /dev/shm). A ping-pong timed by the originator on host a with its one clock
# (one-hop = round trip / 2, so no clock skew between the hosts enters), per payload:
#   iox         originator and peer on host a, iceoryx2 only (no bridge)
#   zenoh-tcp   raw Zenoh between the hosts over plain TCP: the run's Zenoh config, no relay,
#               no iceoryx2
#   zenoh-quic  the same over QUIC, mutual TLS (certificates from `ringswarm-dev pki`)
#   bridge-tcp  originator -> iceoryx2 -> hub relay -> Zenoh -> remote relay -> iceoryx2 ->
#               peer on host b, and back: the run's join, codec, keys and Zenoh config, over
#               plain TCP (what `--insecure` runs)
#   bridge-quic the same over QUIC, mutual TLS (what a run's `quic/` link does)
# Prints a markdown table (p50/p99/p99.9/max, µs) and the ratios of each bridge row to raw
# Zenoh over TCP and to raw Zenoh over the same link; the raw result lines stay in $OUT
# (KEEP=1 keeps it). Needs root and a release build; everything is torn down on exit, also
# on failure.
#   usage: bench-bridge-hop.sh [COUNT] [PERIOD_MS] [PAYLOADS] [WARMUP]
#   e.g.   bench-bridge-hop.sh 10000 1 "state sector-1000" 1000
set -euo pipefail
COUNT=${1:-10000}
PERIOD=${2:-1}
PAYLOADS=${3:-state sector-1000}
WARMUP=${4:-1000}
HERE=$(cd "$(dirname "$0")" && pwd)
S=$HERE/two-hosts.sh
B=${RINGSWARM_BIN_DIR:-$HERE/../../target/release}/ringswarm-dev
[ -x "$B" ] || { echo "bench-bridge-hop: no $B (cargo build --release first)" >&2; exit 2; }
O=$(mktemp -d /tmp/rsh-hop.XXXXXX)
T=""
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${PIDS[@]}"; do wait "$p" 2>/dev/null || true; done
    [ -z "$T" ] || "$S" down "$T"
    [ -n "${KEEP:-}" ] || rm -rf "$O"
}
trap cleanup EXIT
trap 'exit 1' INT TERM
T=$("$S" up)
umask 077
"$B" pki --out "$O/pki" --addr 10.77.0.1
PORT=7450
LOAD0=$(cut -d' ' -f1-3 /proc/loadavg)
T0=$(date +%s)

row() { # ROW PAYLOAD   (ROW = iox | MODE-LINK, MODE zenoh|bridge, LINK tcp|quic)
    local name=$1 payload=$2 f="$O/$1-$2"
    local mode=${name%-*} link=${name#*-}
    local flags=(--payload "$payload" --count "$COUNT" --warmup "$WARMUP" --period-ms "$PERIOD")
    PORT=$((PORT + 1))
    local ep="$link/10.77.0.1:$PORT" hub=() host=()
    if [ "$link" = quic ]; then
        hub=(--credentials "$O/pki/hub.bundle")
        host=(--credentials "$O/pki/host.bundle")
    fi
    # (set -e does not reach into a function called from `||`: every step says its status)
    local rc=0
    case "$name" in
    iox)
        "$S" exec "$T" a "$B" probe ping --mode iox "${flags[@]}" >"$f.a" 2>"$f.a.err" || rc=1
        ;;
    *)
        "$S" exec "$T" b "$B" probe pong --mode "$mode" --payload "$payload" \
            --connect "$ep" "${host[@]}" >"$f.b" 2>"$f.b.err" &
        PIDS+=($!)
        "$S" exec "$T" a "$B" probe ping --mode "$mode" "${flags[@]}" \
            --listen "$ep" "${hub[@]}" >"$f.a" 2>"$f.a.err" || rc=1
        [ $rc -eq 0 ] || kill "${PIDS[-1]}" 2>/dev/null || true
        wait "${PIDS[-1]}" || rc=1
        unset 'PIDS[-1]'
        ;;
    esac
    return $rc
}

for p in $PAYLOADS; do
    for m in iox zenoh-tcp zenoh-quic bridge-tcp bridge-quic; do
        echo "running $m $p ..." >&2
        row "$m" "$p" || { cat "$O/$m-$p".* >&2; exit 1; }
    done
done
LOAD1=$(cut -d' ' -f1-3 /proc/loadavg)
echo "$(($(date +%s) - T0)) s; load average before: $LOAD0, after: $LOAD1; $(nproc) CPUs"
python3 - "$O" "$PAYLOADS" <<'PY'
import json, sys
o, payloads = sys.argv[1], sys.argv[2].split()
def result(mode, p):
    for l in open(f"{o}/{mode}-{p}.a"):
        if l.startswith("{"):
            v = json.loads(l)
            if v.get("event") == "result":
                return v
    raise SystemExit(f"no result line for {mode} {p}")
names = {"iox": "iceoryx2, one host", "zenoh-tcp": "raw Zenoh, TCP",
         "zenoh-quic": "raw Zenoh, QUIC (mutual TLS)", "bridge-tcp": "our bridge, TCP (--insecure)",
         "bridge-quic": "our bridge, QUIC (mutual TLS)"}
rows_all = ("iox", "zenoh-tcp", "zenoh-quic", "bridge-tcp", "bridge-quic")
qs = ("p50", "p99", "p999", "max")
print("| payload | path | round trips | one-hop p50 µs | p99 µs | p99.9 µs | max µs |")
print("|---|---|---:|---:|---:|---:|---:|")
rows = {}
for p in payloads:
    for m in rows_all:
        r = result(m, p)
        h = r["one_hop_us"]
        rows[(m, p)] = h
        print(f"| {p} ({r['bytes']} B) | {names[m]} | {h['count']} | "
              + " | ".join(f"{h[q]:.1f}" for q in qs) + " |")
print()
print("| payload | ratio | p50 | p99 | p99.9 |")
print("|---|---|---:|---:|---:|")
for p in payloads:
    for top, base in (("bridge-quic", "zenoh-tcp"), ("bridge-quic", "zenoh-quic"),
                      ("bridge-tcp", "zenoh-tcp"), ("zenoh-quic", "zenoh-tcp"),
                      ("bridge-quic", "bridge-tcp")):
        b, x = rows[(top, p)], rows[(base, p)]
        print(f"| {p} | {names[top]} / {names[base]} | "
              + " | ".join(f"{b[q] / x[q]:.2f}" for q in qs[:3]) + " |")
print()
for p in payloads:
    for m in ("bridge-tcp", "bridge-quic"):
        r = result(m, p)
        print(f"{p}: {m} connect {r['connect_ms']:.0f} ms, stray {r['stray']}, late {r['late']}, hub relay {json.dumps(r['peer'])}")
PY
