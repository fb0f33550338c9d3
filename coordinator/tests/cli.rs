//! The coordinator binary alone (this file makes cargo build it as an executable for the
//! workspace's process tests).
use std::process::Command;

#[test]
fn missing_scenario_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_ringswarm-coordinator"))
        .args([
            "--run",
            "nofile",
            "--scenario",
            "/nonexistent/scenario.toml",
        ])
        .output()
        .expect("spawn");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scenario"), "{err}");
}

#[test]
fn negative_or_nan_durations_are_usage_errors_not_panics() {
    for (flag, v) in [
        ("--startup-timeout", "-1"),
        ("--mark-timeout", "inf"),
        ("--deadline-ms", "nan"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ringswarm-coordinator"))
            .args(["--run", "x", "--scenario", "/nonexistent.toml"])
            .arg(format!("{flag}={v}"))
            .output()
            .expect("spawn");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {v}: {err}");
        assert!(err.contains(flag) && !err.contains("panicked"), "{err}");
    }
}
