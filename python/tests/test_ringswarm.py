"""The Python bindings: run, overrides, errors, sweep, load, the processes engine, and bit
equality with the CLI (the `ringswarm` binary of the workspace's release build)."""

import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import ringswarm

REPO = pathlib.Path(__file__).resolve().parents[2]

# a small run with something to converge: random start, limited sensing
SMALL = {
    "swarm.agents": 40,
    "swarm.initial": "random-uniform",
    "runtime.seed": 3,
    "plant.t_final": 0.6,
    "control.kp": 100,
    "control.delta": "0.4pi",
}


def cli_binary() -> str:
    """The workspace's `ringswarm` binary: RINGSWARM_BIN, else the release build in
    CARGO_TARGET_DIR or the repository's target/."""
    candidates = [os.environ.get("RINGSWARM_BIN")]
    if os.environ.get("CARGO_TARGET_DIR"):
        candidates.append(os.path.join(os.environ["CARGO_TARGET_DIR"], "release", "ringswarm"))
    candidates.append(str(REPO / "target" / "release" / "ringswarm"))
    for c in candidates:
        if c and os.path.isfile(c) and os.access(c, os.X_OK):
            return c
    pytest.fail(
        "no ringswarm binary: run `cargo build --release` first or set RINGSWARM_BIN "
        f"(looked at {[c for c in candidates if c]})"
    )


def test_run_returns_the_series_as_arrays():
    r = ringswarm.run(SMALL)
    n, samples = 40, 7  # t = 0, 0.1, ..., 0.6
    assert r.summary["engine"] == "inprocess"
    assert r.summary["agents"] == n
    for name in ("t", "tick", "kl", "l2", "w1", "min_gap", "agents_live", "positions_t"):
        assert isinstance(r[name], np.ndarray) and r[name].shape == (samples,), name
    np.testing.assert_allclose(r.t, np.arange(samples) * 0.1, atol=1e-12)
    assert r.tick.tolist() == [100 * k for k in range(samples)]
    assert r.positions.shape == (samples, n)
    assert (r.agents_live == n).all()
    # the swarm moves towards the target: KL, L2 and W1 fall from the random start
    assert r.kl[-1] < 0.5 * r.kl[0] and r.l2[-1] < r.l2[0] and r.w1[-1] < r.w1[0]
    assert r.kl[-1] == r.summary["final_kl"] == r.final_kl
    assert [p[1] for p in r.summary["kl"]] == r.kl.tolist()
    # the last frame is the final positions, in id order
    finals = dict(r.summary["final_positions"])
    assert r.positions[-1].tolist() == [finals[i] for i in range(n)]
    assert r.final_positions.tolist() == r.positions[-1].tolist()
    # the final KDE on the grid holds N agents (count scale) and the target is a density
    m = r.summary["params"]["runtime"]["grid"]
    assert r.grid_x.shape == r.rho.shape == r.rho_d.shape == (m,)
    h = 2 * math.pi / m
    assert abs(r.rho.sum() * h - n) < 1e-6 * n
    assert r.grid_x[0] == -math.pi and abs(r.grid_x[1] - r.grid_x[0] - h) < 1e-15
    assert (r.rho_d > 0).all()
    assert r.out is None


def test_every_form_of_scenario_and_override_gives_the_same_run(tmp_path):
    base = ringswarm.run(SMALL)
    nested = {
        "swarm": {"agents": 40, "initial": "random-uniform"},
        "runtime": {"seed": 3},
        "plant": {"t_final": 0.6},
        "control": {"kp": 100, "delta": "0.4pi"},
    }
    toml_text = (
        '[swarm]\nagents = 40\ninitial = "random-uniform"\n[runtime]\nseed = 3\n'
        '[plant]\nt_final = 0.6\n[control]\nkp = 100\ndelta = "0.4pi"\n'
    )
    path = tmp_path / "small.toml"
    path.write_text(toml_text)
    runs = {
        "nested dict": ringswarm.run(nested),
        "toml text": ringswarm.run(toml_text),
        "path": ringswarm.run(path),
        "str path": ringswarm.run(str(path)),
        "dotted kwargs": ringswarm.run(**SMALL),
        "__ kwargs": ringswarm.run(
            swarm__agents=40,
            swarm__initial="random-uniform",
            runtime__seed=np.int64(3),
            plant__t_final=np.float64(0.6),
            control__kp=100.0,
            control__delta=0.4 * math.pi,
        ),
    }
    for name, r in runs.items():
        assert r.positions.tolist() == base.positions.tolist(), name
        assert r.summary["final_kl"] == base.summary["final_kl"], name
    # overrides come after the scenario, in order
    r = ringswarm.run(toml_text, **{"control.kp": 10, "plant.t_final": 0.2})
    assert r.summary["params"]["control"]["kp"] == 10
    assert r.summary["params"]["swarm"]["agents"] == 40
    assert len(r.t) == 3
    assert r.positions.tolist() != base.positions[:3].tolist()
    # resolve() gives the scenario run() runs, as TOML the CLI reads back
    text = ringswarm.resolve(nested, control__kp=10)
    assert "kp = 10" in text and "agents = 40" in text


def test_bad_keys_and_values_raise_value_error_naming_the_key_and_range(tmp_path):
    with pytest.raises(ValueError, match=r"control\.kp = -1: out of range, allowed"):
        ringswarm.run(control__kp=-1)
    with pytest.raises(ValueError, match=r"control\.delta = .*allowed \(0, π\]|control\.delta"):
        ringswarm.run({"control": {"delta": 4.0}})
    with pytest.raises(ValueError, match=r"unknown key `control\.kq`; allowed keys: name, swarm"):
        ringswarm.run(**{"control.kq": 1})
    with pytest.raises(ValueError, match=r"swarm\.agents = 0: out of range, allowed 1"):
        ringswarm.run("[swarm]\nagents = 0\n")
    with pytest.raises(ValueError, match="invalid scenario TOML"):
        ringswarm.run("[swarm\nagents = 3\n")
    with pytest.raises(ValueError, match="runtime.engine"):
        ringswarm.run(runtime__sync="free")
    with pytest.raises(ValueError, match="engine = 'threads'"):
        ringswarm.run(engine="threads")
    with pytest.raises(TypeError, match="control.kp: a value of type object"):
        ringswarm.run(control__kp=object())
    with pytest.raises(FileNotFoundError, match="no-such.toml"):
        ringswarm.run(tmp_path / "no-such.toml")
    with pytest.raises(ValueError, match="jobs = 0: out of range, allowed 1..=256"):
        ringswarm.sweep({"seeds": 1}, out=tmp_path / "s", jobs=0)
    with pytest.raises(ValueError, match=r"control\.kp=-1.*allowed"):
        ringswarm.sweep({"grid": {"control.kp": [10, -1]}}, out=tmp_path / "s")
    assert not (tmp_path / "s").exists(), "nothing runs before the spec is checked"


def test_progress_is_called_and_its_exception_comes_back():
    seen = []
    ringswarm.run(SMALL, progress=lambda t, tf, kl, n: seen.append((t, tf, n)))
    assert [round(t, 9) for t, _, _ in seen] == [round(0.1 * k, 9) for k in range(7)]
    assert all(tf == 0.6 and n == 40 for _, tf, n in seen)

    def boom(*_):
        raise KeyError("stop")

    with pytest.raises(KeyError, match="stop"):
        ringswarm.run(SMALL, progress=boom)


def test_the_interpreter_is_released_while_the_engine_runs():
    # another Python thread keeps running while a run is under way
    ticks = []
    done = threading.Event()

    def work():
        ringswarm.run(**{**SMALL, "swarm.agents": 200, "plant.t_final": 1.0})
        done.set()

    th = threading.Thread(target=work)
    t0 = time.perf_counter()
    th.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.002)
    th.join()
    wall = time.perf_counter() - t0
    gaps = np.diff([t0] + ticks)
    # held for the whole run, the main thread would wait for all of it in one gap
    assert len(ticks) >= 5 and gaps.max() < 0.5 * wall, (len(ticks), gaps.max(), wall)


def test_sweep_returns_the_per_run_table_and_the_case_statistics(tmp_path):
    spec = {
        "name": "tiny",
        "seeds": 3,
        "set": {"swarm.agents": 24, "plant.t_final": 0.3, "swarm.initial": "random-uniform"},
        "grid": {"control.kp": [10, 100], "control.delta": ["0.4pi", "pi"]},
    }
    out = tmp_path / "sweep"
    calls = []
    t = ringswarm.sweep(spec, out=out, jobs=2, progress=lambda d, n: calls.append((d, n)))
    assert t.runs == 12 and t.ran == 12 and t.kept == 0 and t.missing == 0
    assert list(t.keys()) == [
        "case",
        "label",
        "seed",
        "control.delta",
        "control.kp",
        "final_kl",
        "final_l2",
        "final_w1",
        "settling_time",
        "peak_kl_after_disturbance",
        "wall_s",
    ]
    assert all(len(c) == 12 for c in t.values())
    assert t["case"].tolist() == [c for c in range(4) for _ in range(3)]
    assert t["seed"].tolist() == [0, 1, 2] * 4
    assert t["control.kp"].tolist() == [10.0] * 3 + [100.0] * 3 + [10.0] * 3 + [100.0] * 3
    np.testing.assert_allclose(t["control.delta"][:6], 0.4 * math.pi)
    assert t["label"][0] == "control.delta=0.4pi,control.kp=10"
    assert np.isnan(t["peak_kl_after_disturbance"]).all()
    assert calls[-1] == (12, 12)
    assert t.kl.shape == (12, 4) and t.kl_t.tolist() == pytest.approx([0, 0.1, 0.2, 0.3])
    assert t.kl[:, -1].tolist() == t["final_kl"].tolist()
    # a run of the sweep is the run of its scenario and seed, bit for bit
    one = ringswarm.run(
        spec["set"], **{"control.kp": 100, "control.delta": "pi", "runtime.seed": 2}
    )
    assert t["final_kl"][11] == one.summary["final_kl"]
    # the case statistics are summary.csv's
    assert t.cases["case"].tolist() == [0, 1, 2, 3]
    assert t.cases["final_kl_n"].tolist() == [3] * 4
    np.testing.assert_allclose(t.cases["final_kl_mean"], t["final_kl"].reshape(4, 3).mean(axis=1))
    with open(out / "summary.csv", newline="") as f:
        per_case = list(csv.DictReader(f))
    assert len(per_case) == 4
    for i, cells in enumerate(per_case):
        assert cells["label"] == t.cases["label"][i]
        for col in ("final_kl_mean", "final_kl_ci_lo", "final_kl_ci_hi", "final_w1_sd"):
            assert float(cells[col]) == t.cases[col][i], (col, i)
    assert (out / "runs.csv").is_file()
    # a second call runs only what is missing: nothing
    again = ringswarm.sweep(spec, out=out, jobs=2)
    assert again.ran == 0 and again.kept == 12
    assert again["final_kl"].tolist() == t["final_kl"].tolist()
    if t.arrow is not None:
        assert t.arrow.num_rows == 12 and t.arrow.column_names == list(t.keys())


def test_a_sweep_file_and_its_text_give_the_same_table(tmp_path):
    text = (
        'name = "file"\nseeds = 2\n[set]\n"swarm.agents" = 16\n"plant.t_final" = 0.2\n'
        '[grid]\n"swarm.initial" = ["even", "jittered"]\n'
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    a = ringswarm.sweep(path, out=tmp_path / "a")
    b = ringswarm.sweep(text, out=tmp_path / "b")
    assert a["swarm.initial"].tolist() == ["even", "even", "jittered", "jittered"]
    assert a["final_kl"].tolist() == b["final_kl"].tolist()


def test_load_reads_a_run_back_to_the_last_bit(tmp_path):
    r = ringswarm.run(SMALL, out=tmp_path / "run")
    assert r.out == str(tmp_path / "run")
    for f in ("summary.json", "timeseries.csv", "positions.csv", "provenance.json", "kl.png"):
        assert (tmp_path / "run" / f).is_file(), f
    back = ringswarm.load(tmp_path / "run")
    for name in ringswarm.RunResult.__slots__:
        if name in ("summary", "out"):
            continue
        a, b = getattr(r, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tolist() == b.tolist(), name
    assert back.summary == json.loads((tmp_path / "run" / "summary.json").read_text())
    assert back.summary["final_positions"] == r.summary["final_positions"]
    with pytest.raises(FileNotFoundError, match="summary.json"):
        ringswarm.load(tmp_path / "nothing")


def test_run_equals_the_cli_to_the_last_bit(tmp_path):
    sets = dict(SMALL, **{"plant.t_final": 1.0, "swarm.agents": 60})
    out = tmp_path / "cli"
    cmd = [cli_binary(), "run", "--engine", "inprocess", "--out", str(out), "--quiet"]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    subprocess.run(cmd, check=True, capture_output=True, stdin=subprocess.DEVNULL)
    cli = json.loads((out / "summary.json").read_text())
    py = ringswarm.run(sets)
    assert cli["final_positions"] == py.summary["final_positions"]
    assert [x for _, x in cli["final_positions"]] == py.positions[-1].tolist()
    assert cli["kl"] == py.summary["kl"] and cli["w1"] == py.summary["w1"]
    assert cli["params"] == py.summary["params"]
    # and the CLI's directory loads into the same arrays
    back = ringswarm.load(out)
    assert back.positions.tolist() == py.positions.tolist()
    assert back.rho.tolist() == py.rho.tolist() and back.rho_d.tolist() == py.rho_d.tolist()


def test_the_processes_engine_runs_the_binary_and_loads_its_directory(tmp_path, monkeypatch):
    monkeypatch.setenv("RINGSWARM_BIN", cli_binary())
    sets = {"swarm.agents": 12, "plant.t_final": 0.3, "swarm.initial": "jittered"}
    p = ringswarm.run(sets, engine="processes", out=tmp_path / "p")
    q = ringswarm.run(sets)
    assert p.summary["engine"] == "processes" and p.summary["complete"] is True
    assert p.out == str(tmp_path / "p")
    assert p.positions.shape == q.positions.shape
    np.testing.assert_allclose(p.positions, q.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.kl, q.kl, rtol=1e-9, atol=0)
    # bad input is the CLI's exit 2, a ValueError with its message; nothing runs
    with pytest.raises(ValueError, match="control.controller"):
        ringswarm.run(sets, engine="processes", control__controller="paper-grid")
    monkeypatch.setenv("RINGSWARM_BIN", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="RINGSWARM_BIN"):
        ringswarm.run(sets, engine="processes")


def test_the_limited_sensing_example_runs_and_writes_its_points(tmp_path):
    script = REPO / "examples" / "limited_sensing.py"
    done = subprocess.run(
        [
            sys.executable,
            str(script),
            "--seeds",
            "2",
            "--t-final",
            "0.2",
            "--agents",
            "30",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "limited_sensing.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 15
    assert sorted({float(r["kp"]) for r in rows}) == [10.0, 100.0, 1000.0]
    assert sorted({round(float(r["delta_over_pi"]), 9) for r in rows}) == [0.1, 0.2, 0.4, 0.7, 1.0]
    for r in rows:
        assert int(r["n"]) == 2
        lo, mean, hi = (float(r[k]) for k in ("final_kl_ci_lo", "final_kl_mean", "final_kl_ci_hi"))
        assert lo <= mean <= hi
