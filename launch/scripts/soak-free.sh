#!/usr/bin/env bash
# Free mode for a long time: does any process of a run grow? Runs the default swarm free-running
# (`ringswarm run --sync free`, iceoryx2) for DURATION seconds, samples every process of the run
# (the launcher, the coordinator, each agent) every INTERVAL seconds — resident memory
# (/proc/PID/status VmRSS) and open descriptors (/proc/PID/fd) — and the run's /dev/shm entries,
# then stops it with SIGINT (the launcher's staged stop: partial outputs, `complete: false`).
# Fits a least-squares line per process to the samples after WARM seconds and fails (exit 1) if
# a slope exceeds its bound, or descriptors or /dev/shm entries grew (the second half of the
# samples reaching above the first half's highest count). Prints a Markdown table
# (BENCHMARKS.md) and the run's `free` block. Release build; on a shared machine run it under
# `nice -n 19` (the run's processes inherit it). One sampling process, no fork per sample: the
# sampler must not need more CPU than the run leaves it.
#   usage: soak-free.sh [DURATION_S] [N] [INTERVAL_S]      (default 600 100 10)
# Bounds (env, kB of RSS per minute): AGENT_KB_MIN (default 8: 0.5 MB an hour), COORD_KB_MIN
# (32), LAUNCHER_KB_MIN (200 + 10·N: the launcher keeps every monitor sample — one frame of N
# positions per 0.1 time units, ~0.9 kB at N = 100 — for positions.csv and the plots, so it
# grows with scenario time by design: ~540 kB/min at N = 100 when the world keeps the default
# time scale of 1). WARM (default 60 s). KEEP=1 keeps the samples and the run.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
export SOAK_BIN=${RINGSWARM_BIN_DIR:-$HERE/../../target/release}
exec python3 - "${1:-600}" "${2:-100}" "${3:-10}" <<'PY'
import csv, json, os, shutil, signal, statistics, subprocess, sys, tempfile, time

dur, n, every = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
env = os.environ
warm = float(env.get("WARM", 60))
bound = {
    "agent": float(env.get("AGENT_KB_MIN", 8)),
    "coordinator": float(env.get("COORD_KB_MIN", 32)),
    "launcher": float(env.get("LAUNCHER_KB_MIN", 200 + 10 * n)),
}
out = tempfile.mkdtemp(prefix="rs-soak.")
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
print(f"machine: {cpu} ({os.cpu_count()} cores), kernel {os.uname().release}, "
      f"niceness {os.nice(0)}, load {' '.join(open('/proc/loadavg').read().split()[:3])}")
cmd = [f"{env['SOAK_BIN']}/ringswarm", "run", "--quiet", "--sync", "free", "--agents", str(n),
       "--set", "plant.t_final=100000", "--out", f"{out}/run"]
print(f"command: ringswarm run --quiet --sync free --agents {n} --set plant.t_final=100000, "
      f"SIGINT after {dur:g} s; samples every {every:g} s, slopes after {warm:g} s", flush=True)
log = open(f"{out}/run.log", "w")
launcher = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)


def read(path):
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError:
        return b""


def children(pid):
    """The launcher's children (every process of the run is one)."""
    kids = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            kids += [int(p) for p in read(f"/proc/{pid}/task/{task}/children").split()]
    except OSError:
        pass
    return kids


samples, shm, run_id = [], [], None
t0 = time.monotonic()
try:
    while (now := time.monotonic() - t0) < dur:
        if launcher.poll() is not None:
            log.flush()
            sys.exit(f"the run ended early:\n{open(f'{out}/run.log').read()[-2000:]}")
        for pid in [launcher.pid] + children(launcher.pid):
            argv = read(f"/proc/{pid}/cmdline").split(b"\0")
            name = os.path.basename(argv[0].decode(errors="replace")) if argv else ""
            kind = {"ringswarm": "launcher", "ringswarm-coordinator": "coordinator",
                    "ringswarm-agent": "agent"}.get(name)
            if kind is None:
                continue
            if kind == "agent" and run_id is None and b"--run" in argv:
                run_id = argv[argv.index(b"--run") + 1].decode()
            rss = next((int(l.split()[1]) for l in read(f"/proc/{pid}/status").splitlines()
                        if l.startswith(b"VmRSS:")), None)
            try:
                fds = len(os.listdir(f"/proc/{pid}/fd"))
            except OSError:
                continue
            if rss is not None:
                samples.append((now, pid, kind, rss, fds))
        if run_id:
            shm.append((now, sum(e.startswith(f"rs{run_id}_") for e in os.listdir("/dev/shm"))))
        time.sleep(max(0.0, every - (time.monotonic() - t0 - now)))
finally:
    if launcher.poll() is None:
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(timeout=300)
        except subprocess.TimeoutExpired:
            launcher.send_signal(signal.SIGINT)  # a second Ctrl-C kills the children
            launcher.wait()
    log.close()
print(f"load at the end: {' '.join(open('/proc/loadavg').read().split()[:3])}")

with open(f"{out}/samples.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["t", "pid", "kind", "rss_kb", "fds"])
    w.writerows(samples)


def slope(pts):
    """Least-squares slope of (t s, v), per minute."""
    k = len(pts)
    mt, mv = sum(t for t, _ in pts) / k, sum(v for _, v in pts) / k
    stt = sum((t - mt) ** 2 for t, _ in pts)
    return 60 * sum((t - mt) * (v - mv) for t, v in pts) / stt if stt > 0 else 0.0


series = {}
for t, pid, kind, rss, fds in samples:
    if t >= warm:
        series.setdefault((kind, pid), []).append((t, rss, fds))
ok = True
print()
print("| process | count | samples each | RSS at warm kB (median) | RSS at end kB (median) "
      "| RSS slope kB/min (median / max) | bound kB/min | fds max, first → second half | verdict |")
print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
for kind in ("launcher", "coordinator", "agent"):
    procs = [p for (k, _), p in series.items() if k == kind and len(p) >= 4]
    if not procs:
        print(f"| {kind} | 0 | | | | | | | no samples |")
        ok = False
        continue
    slopes = [slope([(t, r) for t, r, _ in p]) for p in procs]
    halves = [(p[: len(p) // 2], p[len(p) // 2:]) for p in procs]
    fd_a = [max(f for *_, f in a) for a, _ in halves]
    fd_b = [max(f for *_, f in b) for _, b in halves]
    # descriptors come and go (an agent's sector subscribers follow it round the ring): a leak
    # is a second half that reaches above the first half's highest count
    bad = max(slopes) > bound[kind] or any(b > a for a, b in zip(fd_a, fd_b))
    ok &= not bad
    print(f"| {kind} | {len(procs)} | {statistics.median(len(p) for p in procs):.0f} "
          f"| {statistics.median(p[0][1] for p in procs):.0f} "
          f"| {statistics.median(p[-1][1] for p in procs):.0f} "
          f"| {statistics.median(slopes):.2f} / {max(slopes):.2f} | {bound[kind]:g} "
          f"| {max(fd_a)} → {max(fd_b)} | {'FAIL' if bad else 'ok'} |")
late = [v for t, v in shm if t >= warm]
if late:
    grew = max(late[len(late) // 2:]) > max(late[: max(1, len(late) // 2)])
    ok &= not grew
    print(f"| /dev/shm entries of the run | | {len(late)} | {late[0]} | {late[-1]} | | | "
          f"{max(late[: max(1, len(late) // 2)])} → {max(late[len(late) // 2:])} "
          f"| {'FAIL' if grew else 'ok'} |")
try:
    s = json.load(open(f"{out}/run/summary.json"))
    print()
    print(f"run: {s['ticks']} world ticks (scenario t = {s['ticks'] * s['params']['plant']['dt']:.1f}), "
          f"wall {s['wall_s']:.0f} s, complete {s['complete']}, final KL {s['final_kl']:.4f}, "
          f"agents live {s['agents_live']}")
    print("free:", json.dumps(s.get("free")))
except (OSError, KeyError, ValueError) as e:
    print(f"summary.json: {e}")
    ok = False
print()
print("soak: ok" if ok else "soak: FAILED (a slope above its bound, or descriptors or /dev/shm entries grew)")
if env.get("KEEP"):
    print(f"kept: {out}")
else:
    shutil.rmtree(out, ignore_errors=True)
sys.exit(0 if ok else 1)
PY
