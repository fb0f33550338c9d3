# The fault table of docs/guide/faults.md from docs/results/faults/*/summary.json (run.sh calls it).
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
