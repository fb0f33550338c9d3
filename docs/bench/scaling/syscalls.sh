#!/usr/bin/env bash
# System calls per lock-step tick of one agent (id 5) and of the coordinator: a default-scenario
# run (N = 100, Δ = π, iceoryx2) with `strace -c -f` attached to each as soon as it exists and
# until it exits, once with t_f = 1 and once with t_f = 3. Per tick = (count at t_f = 3 − count
# at t_f = 1) / 2000, so start-up and shutdown cancel. Prints one markdown table.
#
# usage: docs/bench/scaling/syscalls.sh   (from the repository root, after cargo build --release)
set -euo pipefail
BIN=${BIN:-./target/release}
command -v strace >/dev/null || { echo "syscalls.sh: strace is not installed" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# pid of the newest process whose command line matches $1, waiting up to 10 s
pid_of() {
  local i p
  for i in $(seq 1 1000); do
    p=$(pgrep -n -f -- "$1" || true)
    if [ -n "$p" ]; then echo "$p"; return 0; fi
    sleep 0.01
  done
  echo "syscalls.sh: no process matching '$1'" >&2
  return 1
}

for T in 1 3; do
  "$BIN/ringswarm" run --agents 100 --set "plant.t_final=$T" --out "$work/run$T" >/dev/null 2>&1 &
  run=$!
  coord=$(pid_of "ringswarm-coordinator .*$work/run$T")
  strace -c -f -o "$work/coord$T" -p "$coord" 2>/dev/null &
  s1=$!
  agent=$(pid_of "ringswarm-agent .*--id 5( |$)")
  strace -c -f -o "$work/agent$T" -p "$agent" 2>/dev/null &
  s2=$!
  wait "$run"
  wait "$s1" "$s2" || true
done

python3 - "$work" <<'EOF'
import sys, re
work = sys.argv[1]
def counts(path):
    c = {}
    for line in open(path):
        f = line.split()
        # % time, seconds, usecs/call, calls, [errors], syscall
        if len(f) >= 5 and re.fullmatch(r"[0-9.]+", f[0]) and f[-1] != "total":
            calls = int(f[3])
            errors = int(f[4]) if len(f) == 6 else 0
            c[f[-1]] = (calls, errors)
    return c
print("| process | per tick |")
print("| --- | ---: |")
for who, name in (("agent", "an agent"), ("coord", "the coordinator")):
    a, b = counts(f"{work}/{who}1"), counts(f"{work}/{who}3")
    per = {}
    for k in set(a) | set(b):
        calls = (b.get(k, (0, 0))[0] - a.get(k, (0, 0))[0]) / 2000
        errs = (b.get(k, (0, 0))[1] - a.get(k, (0, 0))[1]) / 2000
        if calls >= 0.005:
            per[k] = (calls, errs)
    total = sum(v[0] for v in per.values())
    parts = []
    for k, (calls, errs) in sorted(per.items(), key=lambda kv: -kv[1][0]):
        e = f" ({errs:.2f} EAGAIN)" if errs >= 0.005 and k == "recvfrom" else ""
        parts.append(f"{calls:.2f} `{k}`{e}")
    print(f"| {name} | {total:.2f}: " + ", ".join(parts) + " |")
EOF
