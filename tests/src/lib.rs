//! The integration tests live in `tests/`; this library holds what several of them share.
use std::path::PathBuf;

/// A fresh output directory for one test, `<tmp>/ringswarm-<suite>-<pid>-<name>`: unique per
/// test binary (the pid) and per test (`name`), emptied if a previous run left it, not created
/// (the run under test makes it).
pub fn fresh_dir(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ringswarm-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}
