//! The bridge binary's command line: bad input is a usage error (exit 2) naming the flag,
//! never a panic. (Being an integration test of this package also makes `cargo test
//! --workspace` build the binary the two-host tests start.)
use std::process::Command;

fn bridge(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ringswarm-bridge"))
        .args(args)
        .output()
        .expect("run ringswarm-bridge")
}

#[test]
fn bad_flags_are_usage_errors_naming_the_flag() {
    let out = bridge(&[
        "remote",
        "--connect",
        "tcp/127.0.0.1:1",
        "--join-timeout",
        "nan",
    ]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("join-timeout"), "{err}");

    let out = bridge(&["hub", "--run", "r", "--agents", "many"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--agents"));

    let out = bridge(&[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}

#[test]
fn a_missing_credentials_file_is_a_clear_error() {
    let out = bridge(&[
        "hub",
        "--run",
        "r",
        "--agents",
        "4",
        "--remote",
        "2,3",
        "--listen",
        "tcp/127.0.0.1:1",
        "--credentials",
        "/nonexistent/ringswarm-credentials",
        "--open-timeout",
        "0",
    ]);
    assert!(!out.status.success(), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("credentials"), "{err}");
}
