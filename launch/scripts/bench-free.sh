#!/usr/bin/env bash
# Free mode: does the world keep its clock? One invocation runs the default swarm (N = 100)
# free-running at each rate with the agents at niceness 0 (the baseline: every process equal)
# and at each `runtime.agent_nice` / `runtime.world_sched` setting, and prints the achieved
# world and agent rates, the publish→use latency and the final KL. Release build; `fifo` needs
# root.   usage: bench-free.sh [RATES] [T_FINAL] [CONFIGS]
#   RATES   comma-separated Hz (default 200,1000)
#   CONFIGS space-separated nice:sched pairs (default "0:normal 10:normal 19:normal 10:fifo")
set -euo pipefail
RATES=${1:-200,1000}
TF=${2:-2}
CONFIGS=${3:-"0:normal 10:normal 19:normal 10:fifo"}
HERE=$(cd "$(dirname "$0")" && pwd)
B=${RINGSWARM_BIN_DIR:-$HERE/../../target/release}
O=$(mktemp -d /tmp/rs-free.XXXXXX)
trap 'rm -rf $O' EXIT
echo "machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs) ($(nproc) cores), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "| rate Hz | agent nice | world sched | world Hz | late periods | agent Hz | latency p50 µs | p99 µs | p50 ticks | final KL | wall s |"
echo "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"
for r in ${RATES//,/ }; do
    for c in $CONFIGS; do
        n=${c%%:*}
        s=${c##*:}
        d="$O/$r-$n-$s"
        "$B/ringswarm" run --quiet --sync free --set "runtime.rate_hz=$r" --set "plant.t_final=$TF" \
            --set "runtime.agent_nice=$n" --set "runtime.world_sched=$s" --out "$d" >"$d.log" 2>&1 \
            || { echo "| $r | $n | $s | failed: $(tail -1 "$d.log") |"; continue; }
        jq -r --arg r "$r" --arg n "$n" '
            .free as $f |
            "| \($r) | \($n) | \(.world_sched) | \($f.world_rate_hz | floor) | \($f.world_late_ticks) | \($f.agent_rate_hz | floor) | \($f.latency_us.p50 | floor) | \($f.latency_us.p99 | floor) | \($f.latency_us.p50 * ($r | tonumber) / 1e6 * 100 | round / 100) | \(.final_kl * 1e4 | round / 1e4) | \(.wall_s * 10 | round / 10) |"' \
            "$d/summary.json"
    done
done
