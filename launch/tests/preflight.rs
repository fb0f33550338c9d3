//! `ringswarm run` refuses a swarm this machine cannot host (`preflight::check`) before it
//! starts anything: exit code 2, the key and the allowed range on stderr.
use ringswarm_launch::preflight::{self, Machine};
use ringswarm_proto::scenario::Scenario;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

/// The `prlimit(1)` utility on the PATH; the test fails without it (`.ci/run` installs it).
fn prlimit() -> PathBuf {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join("prlimit"))
        .find(|p| p.is_file())
        .unwrap_or_else(|| {
            panic!(
                "this test runs ringswarm under prlimit(1), which is not on the PATH: install \
                 util-linux (Debian/Ubuntu: apt-get install util-linux)"
            )
        })
}

#[test]
fn too_many_agents_for_the_fd_limit_exit_2_and_nothing_starts() {
    let prlimit = prlimit();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let out = std::env::temp_dir().join(format!(
        "ringswarm-preflight-{}-{nanos}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&out);

    // What the run should be told: this machine, with both descriptor limits at 300.
    let sets = [
        "swarm.agents=500".to_string(),
        "plant.t_final=0.01".to_string(),
    ];
    let s = Scenario::from_sources(None, &sets).expect("valid scenario");
    let (grid, sectors) = preflight::shape(&s);
    let m = Machine {
        nofile_soft: 300,
        nofile_hard: 300,
        ..Machine::measure()
    };
    let (max, why) = preflight::max_agents_for(&m, grid, sectors);
    assert!(max < 500, "{max}: {why}");
    assert!(why.contains("for the coordinator"), "{why}");

    let started = Instant::now();
    let o = Command::new(&prlimit)
        .arg("--nofile=300:300")
        .arg("--")
        .arg(env!("CARGO_BIN_EXE_ringswarm"))
        .args(["run", "--agents", "500", "--set", "plant.t_final=0.01"])
        .args(["--quiet", "--out"])
        .arg(&out)
        .output()
        .expect("running ringswarm under prlimit");
    let took = started.elapsed();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);

    assert_eq!(o.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.contains("swarm.agents = 500"), "stderr: {stderr}");
    assert!(
        stderr.contains(&format!("allowed 1..={max} on this machine")),
        "expected 1..={max}; stderr: {stderr}"
    );
    assert!(
        stderr.contains("open-file limit 300 for the coordinator"),
        "stderr: {stderr}"
    );
    // Nothing started: the supervisor writes scenario.toml before it spawns the coordinator,
    // agents come after the coordinator is ready, summary.json at the end.
    assert!(took < Duration::from_secs(2), "took {took:?}");
    assert!(!out.join("scenario.toml").exists(), "{}", out.display());
    assert!(!out.join("summary.json").exists(), "{}", out.display());
    assert!(stdout.trim().is_empty(), "stdout: {stdout}");
    let _ = std::fs::remove_dir_all(&out);
}
