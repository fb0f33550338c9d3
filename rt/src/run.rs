//! A run's identity and its executables: the short unique id that names its iceoryx2
//! namespace, and where the binaries it spawns are.
use std::path::PathBuf;

/// A binary that is neither in `RINGSWARM_BIN_DIR` nor beside the running executable.
#[derive(Debug, thiserror::Error)]
#[error(
    "cannot find the `{name}` binary in {dirs:?}: build the workspace (cargo build --release) \
     or set RINGSWARM_BIN_DIR"
)]
pub struct BinaryNotFound {
    pub name: String,
    pub dirs: Vec<PathBuf>,
}

/// Where the binary `name` is: `RINGSWARM_BIN_DIR`, else next to the running executable (and
/// its parent, for test binaries in `target/<profile>/deps`).
pub fn binary(name: &str) -> Result<PathBuf, BinaryNotFound> {
    let mut dirs = Vec::new();
    if let Ok(d) = std::env::var("RINGSWARM_BIN_DIR") {
        dirs.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.parent() {
            dirs.push(d.to_path_buf());
            if let Some(p) = d.parent() {
                dirs.push(p.to_path_buf());
            }
        }
    }
    dirs.iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| BinaryNotFound {
            name: name.to_string(),
            dirs,
        })
}

/// A short unique run id, [a-z0-9]{≤16}: this process's pid and the clock's nanoseconds.
pub fn run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("r{:x}{:x}", std::process::id() & 0xfffff, nanos & 0xffffff)
}
