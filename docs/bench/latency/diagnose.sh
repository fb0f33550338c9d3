#!/usr/bin/env bash
# Syscalls and context switches per message of one `bench latency` row, measured on its two
# peer processes (`ringswarm-dev latency-peer`), for the reading of `bench latency` in BENCHMARKS.md.
#
#   docs/bench/latency/diagnose.sh TRANSPORT WAIT PAYLOAD SENDER_CPU RECEIVER_CPU
#   e.g. docs/bench/latency/diagnose.sh iceoryx2 blocking state 0 0
#
# TOOL=perf (default: context switches, migrations, CPU time), TOOL=strace (syscall
# counts) or TOOL=record (where the CPU time goes, perf record); N recorded rounds (default 20000) after 1000 warm-up rounds; B the binary.
set -euo pipefail
transport=$1 wait=$2 payload=$3 cpu_tx=$4 cpu_rx=$5
B=${B:-./target/release/ringswarm-dev}
N=${N:-20000}
TOOL=${TOOL:-perf}
run="latdiag$$"
dir=$(mktemp -d /tmp/ringswarm-latdiag.XXXXXX)
cleanup() {
  rm -rf "$dir" "/dev/shm/iox2rs/$run"
  rm -f /dev/shm/rs"${run}"_*
}
trap cleanup EXIT
common=(--transport "$transport" --wait "$wait" --payload "$payload" --warmup 1000
  --count "$N" --run "$run" --dir "$dir")
# extra peer flags, e.g. EXTRA="--event-id-max 0"
read -r -a extra <<< "${EXTRA:-}"
common+=("${extra[@]}")
if [ "$wait" = busy-poll ] && [ "$cpu_tx" = "$cpu_rx" ]; then common+=(--yield-spin); fi
wrap() {
  local role=$1
  shift
  case $TOOL in
    perf) perf stat -e context-switches,cpu-migrations,task-clock -o "$dir/$role.txt" -- "$@" ;;
    record) perf record -e cpu-clock -F 20000 -g -o "$dir/$role.data" -- "$@" 2>/dev/null
      perf report -i "$dir/$role.data" --no-children --percent-limit 2 --stdio -g none \
        --sort dso,symbol > "$dir/$role.txt" 2>/dev/null ;;
    strace) strace -f -c -o "$dir/$role.txt" "$@" ;;
    *) echo "TOOL must be perf, strace or record" >&2; exit 2 ;;
  esac
}
RINGSWARM_LOG=info wrap receiver "$B" latency-peer --role receiver --cpu "$cpu_rx" \
  "${common[@]}" 2> "$dir/receiver.log" &
rx=$!
wrap sender "$B" latency-peer --role sender --cpu "$cpu_tx" "${common[@]}"
wait "$rx" || { cat "$dir/receiver.log" >&2; exit 1; }
total=$((N + 1000 + 1))
echo "== $transport $wait $payload ${EXTRA:-}, sender CPU $cpu_tx, receiver CPU $cpu_rx: $total messages"
grep -o 'n [0-9]* p50 .*' "$dir/receiver.log" || true
for role in sender receiver; do
  echo "-- $role ($TOOL)"
  case $TOOL in
    perf) grep -E 'context-switches|cpu-migrations|task-clock' "$dir/$role.txt" |
      awk -v n="$total" '{gsub(",","",$1);
        if ($2 == "msec") printf "%-18s %10.1f ms  %8.2f µs CPU per message\n", "task-clock", $1, 1000*$1/n;
        else printf "%-18s %10d     %8.2f per message\n", $2, $1, $1/n}' ;;
    strace) awk -v n="$total" 'NR>2 && $NF!="total" && $4+0 >= n/2 {
        printf "%-14s %8d calls %8.2f per message (errors %s)\n", $NF, $4, $4/n, ($5 ~ /^[0-9]+$/ ? $5 : 0)}' "$dir/$role.txt" ;;
    record) grep -vE '^#|^$' "$dir/$role.txt" | head -25 ;;
  esac
done
