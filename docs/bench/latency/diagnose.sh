#!/usr/bin/env bash
# Syscalls and context switches per message of one `bench latency` row, measured on its two
# peer processes (`ringswarm-dev latency-peer`): the world and the agent of a runtime link
# (iceoryx2, uds), or the receiver and the sender of a kernel floor (raw-datagram, futex).
#
#   docs/bench/latency/diagnose.sh TRANSPORT WAIT PAYLOAD FIRST_CPU SECOND_CPU
#   e.g. docs/bench/latency/diagnose.sh iceoryx2 blocking state 0 0
#
# FIRST_CPU runs the process started first (world / receiver), SECOND_CPU the other (agent /
# sender). TOOL=perf (default: context switches, migrations, CPU time), TOOL=strace (syscall
# counts) or TOOL=record (where the CPU time goes, perf record); N recorded rounds (default
# 20000) after 1000 warm-up rounds; B the binary; EXTRA more peer flags.
set -euo pipefail
transport=$1 wait=$2 payload=$3 cpu_first=$4 cpu_second=$5
B=${B:-./target/release/ringswarm-dev}
N=${N:-20000}
TOOL=${TOOL:-perf}
run="latdiag$$"
dir=$(mktemp -d /tmp/ringswarm-latdiag.XXXXXX)
mkdir -p "/dev/shm/iox2rs/$run"
cleanup() {
  rm -rf "$dir" "/dev/shm/iox2rs/$run"
  rm -f /dev/shm/rs"${run}"_*
}
trap cleanup EXIT
case $transport in
  iceoryx2 | uds) first=world second=agent ;;
  *) first=receiver second=sender ;;
esac
common=(--transport "$transport" --wait "$wait" --payload "$payload" --warmup 1000
  --count "$N" --run "$run" --dir "$dir")
read -r -a extra <<< "${EXTRA:-}"
common+=("${extra[@]}")
if [ "$wait" = busy-poll ] && [ "$cpu_first" = "$cpu_second" ]; then common+=(--yield-spin); fi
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
RINGSWARM_LOG=info wrap "$first" "$B" latency-peer --role "$first" --cpu "$cpu_first" \
  "${common[@]}" 2> "$dir/$first.log" &
pid=$!
RINGSWARM_LOG=info wrap "$second" "$B" latency-peer --role "$second" --cpu "$cpu_second" \
  "${common[@]}" 2> "$dir/$second.log"
wait "$pid" || { cat "$dir/$first.log" >&2; exit 1; }
total=$((N + 1000 + 1))
echo "== $transport $wait $payload ${EXTRA:-}, $first CPU $cpu_first, $second CPU $cpu_second: $total messages"
cat "$dir/$first.log" "$dir/$second.log" | grep -oE 'n [0-9]* p50 .*|link calls: .*' || true
for role in "$first" "$second"; do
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
