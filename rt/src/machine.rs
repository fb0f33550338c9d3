//! The machine a benchmark ran on, recorded beside every figure.
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub kernel: String,
    pub rustc: String,
}

impl Machine {
    pub fn detect() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|v| v.trim().to_string())
            })
            .unwrap_or_default();
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .map(|s| s.trim().to_string())
            .unwrap_or_default();
        let rustc = std::process::Command::new("rustc")
            .arg("--version")
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        Self {
            cpu,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            kernel,
            rustc,
        }
    }

    /// One line for the top of a table.
    pub fn line(&self) -> String {
        format!(
            "machine: {} ({} cores), kernel {}, {}",
            self.cpu, self.cores, self.kernel, self.rustc
        )
    }
}

/// The 1-, 5- and 15-minute load averages from `/proc/loadavg` ("" where it cannot be read):
/// recorded beside figures taken on a machine that may be shared.
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// User + system CPU seconds of this process so far (`getrusage(RUSAGE_SELF)`).
pub fn cpu_seconds() -> nix::Result<f64> {
    use nix::sys::resource::{getrusage, UsageWho};
    use nix::sys::time::TimeValLike;
    let u = getrusage(UsageWho::RUSAGE_SELF)?;
    Ok((u.user_time().num_microseconds() + u.system_time().num_microseconds()) as f64 * 1e-6)
}
