//! The `ringswarm-dev` binary: its tools are there, and bad input is a usage error, not a panic.
//! (Its being an integration test also makes `cargo test` build the binary the benches and the
//! other tests spawn.)
use std::process::Command;

fn dev() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ringswarm-dev"))
}

#[test]
fn every_tool_is_listed() {
    let o = dev().arg("--help").output().expect("spawn");
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for tool in [
        "engine-case",
        "floor-world",
        "floor-agent",
        "latency-peer",
        "probe",
        "rogue",
    ] {
        assert!(
            text.contains(tool),
            "`ringswarm-dev --help` lacks {tool}:\n{text}"
        );
    }
}

#[test]
fn bad_flags_are_usage_errors() {
    for args in [
        &["engine-case", "--agents", "ten"][..],
        &["floor-agent", "--run", "x"],
        &["rogue", "--connect", "tcp/127.0.0.1:1", "--seconds", "-1"],
        &["no-such-tool"],
    ] {
        let o = dev().args(args).output().expect("spawn");
        assert_eq!(o.status.code(), Some(2), "{args:?}: {o:?}");
    }
}
