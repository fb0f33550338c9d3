"""The paper's limited-sensing study from random starts, with the Python bindings.

K_p in {10, 100, 1000} x Delta in {0.1, 0.2, 0.4, 0.7, 1.0}*pi on the paper's set-up (N = 100,
target vonMises(0, 4), t_f = 6, the scenario's defaults), each case run from `--seeds`
`random-uniform` layouts (runtime.seed = 0, 1, ...) instead of the one even layout of
`ringswarm experiment limited-sensing`. Draws the final KL against Delta, one line per K_p,
with the seeded bootstrap 95 % interval of its mean as a band (matplotlib if it is installed),
and always writes the points as CSV.

    pip install ./python            # once, from the repository
    python examples/limited_sensing.py --seeds 20      # 300 runs
    python examples/limited_sensing.py --seeds 2       # a quick look

The sweep directory (default runs/sweep-limited-sensing-random) keeps every run: a second
invocation with more seeds runs only the new ones.
"""

import argparse
import csv
import math
import os
import sys
import time

import ringswarm

KP = [10, 100, 1000]
DELTA = ["0.1pi", "0.2pi", "0.4pi", "0.7pi", "pi"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="random layouts per case (20)")
    ap.add_argument("--out", default=None, help="sweep directory")
    ap.add_argument("--jobs", type=int, default=None, help="runs at once (the cores)")
    ap.add_argument("--t-final", type=float, default=6.0, help="t_f (6, the paper's)")
    ap.add_argument("--agents", type=int, default=100, help="N (100, the paper's)")
    a = ap.parse_args()
    spec = {
        "name": "limited-sensing-random",
        "seeds": a.seeds,
        "set": {
            "swarm.initial": "random-uniform",
            "swarm.agents": a.agents,
            "plant.t_final": a.t_final,
        },
        "grid": {"control.kp": KP, "control.delta": DELTA},
    }
    out = a.out or os.path.join("runs", "sweep-limited-sensing-random")
    t0 = time.perf_counter()
    try:
        table = ringswarm.sweep(
            spec,
            out=out,
            jobs=a.jobs,
            progress=lambda done, total: print(f"\r{done}/{total} runs", end="", flush=True),
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"\r{table.runs} runs ({table.ran} now) in {time.perf_counter() - t0:.1f} s -> {out}")

    cases = table.cases
    rows = []
    for i in range(len(cases["case"])):
        rows.append(
            {
                "kp": cases["control.kp"][i],
                "delta_over_pi": cases["control.delta"][i] / math.pi,
                "n": int(cases["final_kl_n"][i]),
                "final_kl_mean": cases["final_kl_mean"][i],
                "final_kl_ci_lo": cases["final_kl_ci_lo"][i],
                "final_kl_ci_hi": cases["final_kl_ci_hi"][i],
            }
        )
    rows.sort(key=lambda r: (r["kp"], r["delta_over_pi"]))
    print(f"{'K_p':>6} {'Δ/π':>5} {'n':>3} {'final KL':>10}  95 % interval")
    for r in rows:
        print(
            f"{r['kp']:>6g} {r['delta_over_pi']:>5.1f} {r['n']:>3} {r['final_kl_mean']:>10.4f}  "
            f"[{r['final_kl_ci_lo']:.4f}, {r['final_kl_ci_hi']:.4f}]"
        )
    path = os.path.join(out, "limited_sensing.csv")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"points: {path}")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no plot (pip install matplotlib), the CSV has the points")
        return 0
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for kp in KP:
        mine = [r for r in rows if r["kp"] == kp]
        x = [r["delta_over_pi"] for r in mine]
        (line,) = ax.plot(x, [r["final_kl_mean"] for r in mine], marker="o", label=f"$K_p$ = {kp}")
        ax.fill_between(
            x,
            [r["final_kl_ci_lo"] for r in mine],
            [r["final_kl_ci_hi"] for r in mine],
            color=line.get_color(),
            alpha=0.2,
            linewidth=0,
        )
    ax.set_yscale("log")
    ax.set_xlabel("sensing half-width Δ / π")
    ax.set_ylabel(r"final KL($\rho \,\|\, \rho^d$)")
    ax.set_title(f"limited sensing: {a.seeds} random-uniform layouts per case\nmean and 95 % interval")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    png = os.path.join(out, "limited_sensing.png")
    fig.savefig(png, dpi=130)
    print(f"plot: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
