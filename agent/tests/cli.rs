//! The agent binary alone: it is built for the workspace's process tests (this file makes cargo
//! build it as an executable), and a bad invocation fails clearly instead of hanging.
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn bad_run_id_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_ringswarm-agent"))
        .args(["--id", "0", "--run", "NOT/VALID", "--agents", "1"])
        .output()
        .expect("spawn");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--run"));
}

#[test]
fn missing_coordinator_times_out_instead_of_hanging() {
    let t0 = Instant::now();
    let run = format!("nocoord{}", std::process::id() % 100_000);
    let out = Command::new(env!("CARGO_BIN_EXE_ringswarm-agent"))
        .args([
            "--id",
            "0",
            "--run",
            &run,
            "--agents",
            "1",
            "--open-timeout",
            "0.5",
        ])
        .output()
        .expect("spawn");
    // the agent's node made the run's root; nobody owns it: remove it (and anything of it)
    let ns = ringswarm_transport::iox::RunNamespace::new(&run).expect("namespace");
    let _ = ns.remove_all();
    assert!(ns.leftovers().is_empty(), "{:?}", ns.leftovers());
    assert!(!out.status.success());
    assert!(t0.elapsed() < Duration::from_secs(10));
}

#[test]
fn negative_or_nan_durations_are_usage_errors_not_panics() {
    for (flag, v) in [
        ("--open-timeout", "-1"),
        ("--open-timeout", "nan"),
        ("--free-rate", "0"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ringswarm-agent"))
            .args(["--id", "0", "--run", "x", "--agents", "1"])
            .arg(format!("{flag}={v}"))
            .output()
            .expect("spawn");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {v}: {err}");
        assert!(err.contains(flag) && !err.contains("panicked"), "{err}");
    }
}
