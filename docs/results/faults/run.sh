#!/usr/bin/env bash
# Re-measures the README's fault table: the default scenario (N = 100, K_p = 10, Δ = π, t_f = 6)
# under each fault of DESIGN §8, as real processes. Needs `cargo build --release` first.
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
python3 - "$out" <<'PY'
import json, sys, os
out = sys.argv[1]
rows = ["| case | fault | detected as | at t | detection (ms) | N_live after | back at t | KL before | KL peak | KL at end | settled at t | mass error peak | repaired at t | stale agent-ticks | complete |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
f3 = lambda v: "–" if v is None else f"{v:.3f}"
f4 = lambda v: "–" if v is None else f"{v:.4f}"
for name in ["none", "kill-agents", "kill-agents-limited", "stop-agent", "restart-agent", "late-join", "coordinator-restart", "coordinator-lost", "free-coordinator-restart"]:
    d = json.load(open(os.path.join(out, name, "summary.json")))
    fs = d["faults"] or [None]
    for f in fs:
        e = f["effect"] if f else {}
        rows.append("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |".format(
            name, f["spec"] if f else ("late join of 10 at t=1" if name == "late-join" else "–"),
            e.get("detected_as", "–"), f3(e.get("detected_at")),
            "–" if e.get("detection_ms") is None else f"{e['detection_ms']:.0f}",
            e.get("live_after") or d["agents_live"], f3(e.get("rejoined_at")), f4(e.get("kl_before")),
            f4(e.get("kl_peak")), f4(d["final_kl"]), f3(e.get("reconverged_at")),
            e.get("mass_err_peak", d["mass_coord_error_max"]), f3(e.get("mass_repaired_at")),
            d["stale_agent_ticks"], d["complete"]))
print("\n".join(rows))
PY
