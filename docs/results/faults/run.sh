#!/usr/bin/env bash
# Re-measures the fault table of docs/guide/faults.md: the default scenario (N = 100, K_p = 10, Δ = π, t_f = 6)
# under each fault (docs/ARCHITECTURE.md, "Faults and recovery"), as real processes. Needs `cargo build --release` first.
# Usage: docs/results/faults/run.sh   (about 4 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=./target/release/ringswarm
out=docs/results/faults
run() { # name, args…
  local name=$1; shift
  rm -rf "$out/$name"
  "$bin" run --quiet --out "$out/$name" "$@" | tail -n 3
}
run none
run kill-agents --fault kill:agents=10@2.0
run kill-agents-limited --set control.kp=100 --set control.delta=0.2pi --fault kill:agents=10@2.0
run stop-agent --fault stop:agent=3@1.0..1.5
run restart-agent --fault restart:agent=7@2.5
run late-join --set swarm.late_join=10 --set swarm.late_join_at=1.0
run coordinator-restart --fault kill:coordinator@3.0..3.2
run coordinator-lost --fault kill:coordinator@3.0
run free-coordinator-restart --sync free --fault kill:coordinator@3.0..3.5
python3 "$out/table.py" "$out"
