//! Records the git commit the library is built from, where the source is a git checkout
//! (`provenance.json` reports it; elsewhere it is unknown).
fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let head = dir.join(".git").join("HEAD");
    println!("cargo:rerun-if-changed={}", head.display());
    if let Ok(text) = std::fs::read_to_string(&head) {
        if let Some(r) = text.trim().strip_prefix("ref: ") {
            println!(
                "cargo:rerun-if-changed={}",
                dir.join(".git").join(r).display()
            );
        }
    }
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(&dir)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| s.len() == 40);
    if let Some(c) = commit {
        println!("cargo:rustc-env=RINGSWARM_GIT_COMMIT={c}");
    }
}
