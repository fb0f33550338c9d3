//! `ringswarm-coordinator --run RUN --scenario FILE`: the mission, the world, the clock and
//! the monitor as one process (DESIGN §5). Reports to the launcher as JSON lines on stdout.
use anyhow::{Context, Result};
use clap::Parser;
use ringswarm_coordinator::coordinator::Coordinator;
use ringswarm_coordinator::link::IoxWorld;
use ringswarm_coordinator::report::Report;
use ringswarm_coordinator::runtime::{self, Options};
use ringswarm_proto::iox::RunNamespace;
use ringswarm_proto::msg::MissionParams;
use ringswarm_proto::scenario::Scenario;
use ringswarm_proto::sectors::Sectors;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "ringswarm-coordinator",
    about = "The ringswarm coordinator process"
)]
struct Args {
    /// Run id (the iceoryx2 namespace).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// Per-tick deadline for the agents' states, ms.
    #[arg(long, default_value_t = 1000)]
    deadline_ms: u64,
    /// Seconds to wait for every agent's initial state.
    #[arg(long, default_value_t = 60.0)]
    startup_timeout: f64,
}

fn main() {
    ringswarm_proto::guard::init_logs();
    ringswarm_proto::guard::arm(Duration::from_millis(200));
    ringswarm_proto::guard::raise_fd_limit();
    if let Err(e) = run(Args::parse()) {
        eprintln!("coordinator: {e:#}");
        std::process::exit(1);
    }
}

fn emit(r: Report) {
    let mut out = std::io::stdout().lock();
    // the launcher reads line by line; a closed pipe means it is gone, and the guard handles that
    let _ = writeln!(out, "{}", r.line());
    let _ = out.flush();
}

fn run(a: Args) -> Result<()> {
    let scenario = Scenario::load(&a.scenario).context("--scenario")?;
    let ns = RunNamespace::new(&a.run).context("--run")?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let blob = ringswarm_proto::codec::encode(&MissionParams {
        scenario_toml: scenario.to_toml_string(),
    })
    .context("encoding the mission parameters")?;
    let n = scenario.swarm.agents;
    let sectors = Sectors::for_radius(scenario.sensing_radius()).count();
    let mut link = IoxWorld::create(&ns, n, sectors, scenario.runtime.grid, &blob)
        .with_context(|| format!("creating the services of run {}", a.run))?;
    emit(Report::Ready { agents: n, sectors });
    let mut coord = Coordinator::new(&scenario);
    let opts = Options {
        deadline: Duration::from_millis(a.deadline_ms),
        startup_timeout: Duration::from_secs_f64(a.startup_timeout),
        stop,
    };
    runtime::run(&mut coord, &mut link, &opts, &mut emit).context("lock-step run")?;
    Ok(())
}
