//! `ringswarm sweep`: the outputs, resuming, Ctrl-C, bad sweep files.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ringswarm"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ringswarm-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    d
}

fn sweep_file(dir: &Path, seeds: u32, t_final: f64) -> PathBuf {
    let f = dir.join("sweep.toml");
    std::fs::write(
        &f,
        format!(
            "name = \"t\"\nseeds = {seeds}\n[set]\n\"swarm.agents\" = 20\n\
             \"plant.t_final\" = {t_final}\n\"swarm.initial\" = \"random-uniform\"\n\
             [grid]\n\"control.kp\" = [10, 50]\n"
        ),
    )
    .expect("sweep file");
    f
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .lines()
        .map(str::to_string)
        .collect()
}

fn sweep(file: &Path, out: &Path) -> String {
    let o = bin()
        .args(["sweep", "--quiet", "--out"])
        .arg(out)
        .arg(file)
        .output()
        .expect("spawn");
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    text
}

#[test]
fn a_sweep_writes_runs_summary_plots_and_resumes() {
    let dir = tmp("resume");
    let file = sweep_file(&dir, 3, 0.5);
    let out = dir.join("out");
    let said = sweep(&file, &out);
    assert!(
        said.contains("6 runs (6 run now, 0 from before, 0 missing)"),
        "{said}"
    );
    let runs = lines(&out.join("runs.csv"));
    assert_eq!(runs.len(), 7, "{runs:?}");
    assert!(runs[0].starts_with("case,label,seed,control.kp,final_kl,final_l2,final_w1"));
    let summary = lines(&out.join("summary.csv"));
    assert_eq!(summary.len(), 3, "{summary:?}");
    // n = 3 seeds per case, and the interval brackets the mean
    let head: Vec<&str> = summary[0].split(',').collect();
    let row: Vec<&str> = summary[1].split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    assert_eq!(row[col("final_kl_n")], "3");
    let v = |name: &str| row[col(name)].parse::<f64>().expect(name);
    assert!(v("final_kl_ci_lo") <= v("final_kl_mean") && v("final_kl_mean") <= v("final_kl_ci_hi"));
    assert!(
        v("final_kl_sd") > 0.0,
        "different seeds, different layouts: {row:?}"
    );
    for f in [
        "runs.parquet",
        "final_kl.png",
        "final_w1.svg",
        "kl_t.png",
        "provenance.json",
        "sweep.toml",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("provenance.json")).expect("read"))
            .expect("json");
    assert_eq!(p["scenario_sha256"].as_str().map(str::len), Some(64), "{p}");
    // again: nothing to do; one run file removed: that one only
    let said = sweep(&file, &out);
    assert!(
        said.contains("(0 run now, 6 from before, 0 missing)"),
        "{said}"
    );
    let gone = out.join("runs").join("case-0001-seed-2.json");
    std::fs::remove_file(&gone).expect("rm");
    let said = sweep(&file, &out);
    assert!(
        said.contains("(1 run now, 5 from before, 0 missing)"),
        "{said}"
    );
    assert_eq!(
        lines(&out.join("summary.csv")),
        summary,
        "the same numbers again"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_keeps_every_finished_run() {
    let dir = tmp("ctrlc");
    let file = sweep_file(&dir, 200, 2.0);
    let out = dir.join("out");
    let child = bin()
        .args(["sweep", "--quiet", "--jobs", "1", "--out"])
        .arg(&out)
        .arg(&file)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let count = || {
        std::fs::read_dir(out.join("runs"))
            .map(|d| {
                d.flatten()
                    .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                    .count()
            })
            .unwrap_or(0)
    };
    let t0 = std::time::Instant::now();
    while count() < 2 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("SIGINT");
    let o = child.wait_with_output().expect("wait");
    assert!(o.status.success(), "{o:?}");
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("interrupted"), "{said}");
    let kept = count();
    assert!((2..400).contains(&kept), "{kept} runs kept");
    // the outputs hold what finished
    assert_eq!(lines(&out.join("runs.csv")).len(), kept + 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_sweep_file_is_exit_2_naming_the_key() {
    let dir = tmp("bad");
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[grid]\n\"control.kp\" = [10, -1]\n").expect("write");
    let o = bin().arg("sweep").arg(&f).output().expect("spawn");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("control.kp") && err.contains("allowed"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
