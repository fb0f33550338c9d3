//! `ringswarm bench scaling` (not built yet).
use anyhow::Result;
use std::path::Path;

/// Flags of `ringswarm bench scaling`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {}

/// Runs the benchmark, writes `bench.json` and plots into `out`, prints the table.
pub fn run(_args: &Args, _out: &Path) -> Result<()> {
    anyhow::bail!("bench scaling: not implemented yet")
}
