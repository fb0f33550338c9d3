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
