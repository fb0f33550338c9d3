//! `ringswarm bench latency` (not built yet).
use anyhow::Result;
use std::path::Path;

/// Flags of `ringswarm bench latency`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {}

/// Runs the benchmark, writes `bench.json` and plots into `out`, prints the table.
pub fn run(_args: &Args, _out: &Path) -> Result<()> {
    anyhow::bail!("bench latency: not implemented yet")
}
