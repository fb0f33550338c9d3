//! `ringswarm`: run scenarios, the paper's experiments and benchmarks (docs/guide/cli.md).
use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use ringswarm::engine::run_inprocess;
use ringswarm::experiment::{self, ExperimentName};
use ringswarm::fault::{FaultSpec, Target};
use ringswarm::output::{default_out_dir, write_run};
use ringswarm::report::Progress;
use ringswarm_launch::bench;
use ringswarm_launch::cli::{
    BenchArgs, BenchCommand, Cli, Command, ExperimentArgs, HostArgs, RunArgs, SweepArgs,
};
use ringswarm_launch::preflight;
use ringswarm_launch::processes::{self, run_processes_on, Binaries};
use ringswarm_proto::scenario::{ControllerKind, Engine, Scenario, SyncMode, Transport};
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code for bad input (scenario, flags): nothing was started.
const EXIT_USAGE: u8 = 2;

fn main() -> ExitCode {
    ringswarm_rt::guard::init_logs();
    // one stdout pipe and one pidfd per agent: the default soft limit (1024) would cap N
    ringswarm_rt::guard::raise_fd_limit();
    let cli = Cli::parse();
    let result = match cli.command.unwrap_or(Command::Run(RunArgs::default())) {
        Command::Run(a) => {
            // a launcher started by another process (the latency bench's swarm load) must not
            // outlive it; a no-op unless RINGSWARM_PARENT_PID is set
            ringswarm_rt::guard::arm(std::time::Duration::from_millis(200));
            run(a)
        }
        Command::Experiment(a) => run_experiment(a),
        Command::Sweep(a) => run_sweep(a),
        Command::Bench(a) => run_bench(a),
        Command::Host(a) => {
            ringswarm_rt::guard::arm(std::time::Duration::from_millis(200));
            run_host(a)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<ringswarm_proto::scenario::ScenarioError>()
                .is_some()
                || e.downcast_ref::<ringswarm::fault::FaultError>().is_some()
                || e.downcast_ref::<ringswarm::sweep::spec::SpecError>()
                    .is_some()
            {
                ExitCode::from(EXIT_USAGE)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn scenario_from(args: &RunArgs) -> Result<Scenario> {
    let mut sets = args.sets.clone();
    if let Some(e) = args.engine {
        sets.push(format!("runtime.engine={e}"));
    }
    if let Some(n) = args.agents {
        sets.push(format!("swarm.agents={n}"));
    }
    if let Some(s) = args.sync {
        sets.push(format!("runtime.sync={s}"));
    }
    if let Some(t) = args.transport {
        sets.push(format!("runtime.transport={t}"));
    }
    Ok(Scenario::from_sources(args.scenario.as_deref(), &sets)?)
}

fn bar(total: f64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new((total * 1000.0).round() as u64);
    pb.set_style(
        ProgressStyle::with_template("{bar:40} t = {msg} [{elapsed_precise}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn run(args: RunArgs) -> Result<()> {
    let s = scenario_from(&args)?;
    let faults = args
        .faults
        .iter()
        .map(|f| f.parse::<FaultSpec>())
        .collect::<Result<Vec<_>, _>>()?;
    // checked before anything starts: a bad plan is bad input (exit 2)
    ringswarm::fault::plan(&faults, s.swarm.agents, s.plant.t_final, s.runtime.seed)?;
    for f in &faults {
        // a coordinator outage lasts (T2 − T)/(dt·rate_hz) wall seconds (see `processes`)
        let outage = f
            .until
            .map(|t2| (t2 - f.at) / (s.plant.dt * s.runtime.rate_hz));
        if let (Target::Coordinator, Some(w)) = (f.target, outage) {
            if w >= s.runtime.coordinator_grace {
                return Err(ringswarm_proto::scenario::ScenarioError::Invalid {
                    key: "runtime.coordinator_grace".into(),
                    reason: format!(
                        "--fault {:?}: the coordinator would be away {w:.2} s, the agents give up \
                         after {} s; raise runtime.coordinator_grace or shorten the outage \
                         (or drop `..T2` to test agents stopping by themselves)",
                        f.text, s.runtime.coordinator_grace
                    ),
                }
                .into());
            }
        }
    }
    if s.runtime.engine == Engine::Inprocess {
        let usage = |what: &str| ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "runtime.engine".into(),
            reason: format!("inprocess: {what} needs --engine processes"),
        };
        if s.runtime.sync == SyncMode::Free {
            return Err(
                usage("--sync free (the in-process engine is lock-step by construction)").into(),
            );
        }
        if !faults.is_empty() {
            return Err(usage("--fault (faults are real signals to real processes)").into());
        }
        if s.swarm.late_join > 0 {
            return Err(usage("swarm.late_join (late joiners are processes started later)").into());
        }
    } else {
        if s.control.controller == ControllerKind::PaperGrid {
            return Err(ringswarm_proto::scenario::ScenarioError::Invalid {
                key: "control.controller".into(),
                reason: "paper-grid is the centralised reference (one grid law over every \
                         agent's position); it runs only with --engine inprocess. Agent \
                         processes run the local law"
                    .into(),
            }
            .into());
        }
        ringswarm_launch::preflight::check(&s)?;
    }
    let out = args.out.clone().unwrap_or_else(|| default_out_dir(&s.name));
    let remotes = remotes_of(&args, &s, &faults, &out)?;
    let pb = bar(s.plant.t_final, args.quiet);
    let mut on_progress = |p: Progress| {
        pb.set_position((p.t * 1000.0).round() as u64);
        pb.set_message(format!(
            "{:.2}/{:.2}  KL {:.4}  live {}",
            p.t, p.t_final, p.kl, p.n_live
        ));
    };
    let rec = match s.runtime.engine {
        Engine::Inprocess => run_inprocess(&s, &mut on_progress)?,
        Engine::Processes => {
            let bins = Binaries::locate()?;
            let rec = run_processes_on(&s, &out, &bins, &faults, &remotes, &mut on_progress);
            let missing: Vec<String> = remotes
                .iter()
                .filter(|r| r.joined_host().is_none())
                .map(|r| {
                    format!(
                        "agents {}..{} (--connect {})",
                        r.ids.start, r.ids.end, r.listen
                    )
                })
                .collect();
            match rec {
                Err(e) if !missing.is_empty() => {
                    return Err(e.context(format!(
                        "never joined: {}; no `ringswarm host` came for them",
                        missing.join(", ")
                    )))
                }
                rec => rec?,
            }
        }
    };
    pb.finish_and_clear();
    if !remotes.is_empty() {
        ringswarm_launch::hosts::write_hosts(&out, s.swarm.agents, &remotes)?;
    }
    write_run(&out, &rec, s.runtime.grid).with_context(|| format!("writing {}", out.display()))?;
    if let Some(e) = &rec.error {
        // what was measured is written; the run still failed
        anyhow::bail!("{e} (partial results in {})", out.display());
    }
    let sm = &rec.summary;
    for f in &sm.faults {
        let e = &f.effect;
        println!(
            "fault {}: {} at t={}, live after {}, KL before {} peak {} after {}",
            f.spec,
            e.detected_as,
            e.detected_at.map_or("-".into(), |t| format!("{t:.3}")),
            e.live_after.map_or("-".into(), |n| n.to_string()),
            fmt_kl(e.kl_before),
            fmt_kl(e.kl_peak),
            fmt_kl(e.kl_after),
        );
    }
    if let Some(n) = &sm.note {
        println!("incomplete: {n}");
    }
    println!(
        "{}: {} agents ({} live), {} controller, {} scale, final KL {:.4}, {} ticks in {:.2} s (tick p50 {:.3} ms) -> {}",
        sm.scenario,
        sm.agents,
        sm.agents_live,
        sm.controller,
        sm.scale,
        sm.final_kl,
        sm.ticks,
        sm.wall_s,
        sm.tick_ms.p50,
        out.display()
    );
    Ok(())
}

/// `--listen`/`--remote-agents` (one pair per remote host), checked (exit 2 on bad input) and
/// prepared (credentials per host).
fn remotes_of(
    args: &RunArgs,
    s: &Scenario,
    faults: &[FaultSpec],
    out: &std::path::Path,
) -> Result<Vec<ringswarm_launch::hosts::Remote>> {
    if args.remote_agents.is_empty() {
        return Ok(Vec::new());
    }
    let usage = |reason: &str| ringswarm_proto::scenario::ScenarioError::Invalid {
        key: "--remote-agents".into(),
        reason: reason.into(),
    };
    if s.runtime.engine != Engine::Processes || s.runtime.transport != Transport::Iceoryx2 {
        return Err(usage("needs --engine processes over the iceoryx2 transport").into());
    }
    if s.swarm.late_join > 0 {
        return Err(usage("swarm.late_join is not supported across hosts yet").into());
    }
    if s.runtime.wakeup == ringswarm_proto::scenario::Wakeup::Shm {
        return Err(usage(
            "runtime.wakeup = \"shm\" wakes processes of one host only; use \"socket\" across hosts",
        )
        .into());
    }
    ringswarm_launch::hosts::check_faults(faults)?;
    let host_timeout = args
        .host_timeout
        .unwrap_or(ringswarm_launch::hosts::DEFAULT_HOST_TIMEOUT_S);
    if host_timeout >= s.runtime.coordinator_grace {
        // until a silent host is given up the lock-step may wait for its agents (a dead bridge
        // on quic/ sends nothing): the other agents must hold longer than that
        return Err(ringswarm_proto::scenario::ScenarioError::Invalid {
            key: "--host-timeout".into(),
            reason: format!(
                "{host_timeout} s must be shorter than runtime.coordinator_grace = {} s: a \
                 silent host is given up only after the host timeout, the tick may wait for \
                 its agents until then, and every other agent stops by itself after the grace",
                s.runtime.coordinator_grace
            ),
        }
        .into());
    }
    let brought = match (&args.tls_ca, &args.tls_cert, &args.tls_key) {
        (Some(ca), Some(cert), Some(key)) => Some(
            ringswarm_bridge::creds::TlsMaterial::load_files(ca, cert, key).map_err(|e| {
                ringswarm_proto::scenario::ScenarioError::Invalid {
                    key: "--tls-ca/--tls-cert/--tls-key".into(),
                    reason: e.to_string(),
                }
            })?,
        ),
        _ => None,
    };
    ringswarm_launch::hosts::prepare_hosts(
        &args.remote_agents,
        &args.listen,
        s.swarm.agents,
        out,
        host_timeout,
        &ringswarm_launch::hosts::LinkSecurity {
            insecure: args.insecure,
            brought,
        },
    )
}

fn run_host(a: HostArgs) -> Result<()> {
    let out = a.out.clone().unwrap_or_else(|| default_out_dir("host"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    ringswarm_launch::processes::run_host(
        &a.connect,
        &ringswarm_bridge::creds::TlsSource {
            bundle: a.credentials.clone(),
            ca: a.tls_ca.clone(),
            cert: a.tls_cert.clone(),
            key: a.tls_key.clone(),
        },
        a.insecure,
        a.name.as_deref(),
        &out,
        &Binaries::locate()?,
    )?;
    println!("host done -> {}", out.display());
    Ok(())
}

fn fmt_kl(v: Option<f64>) -> String {
    v.map_or("-".into(), |k| format!("{k:.4}"))
}

fn run_experiment(args: ExperimentArgs) -> Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&format!("experiment-{}", args.name)));
    if args.name == ExperimentName::Robustness {
        let opts = experiment::robustness::Options {
            seeds: args.seeds.unwrap_or(experiment::robustness::DEFAULT_SEEDS),
            jobs: args.jobs.map_or_else(
                || std::thread::available_parallelism().map_or(1, |n| n.get()),
                |j| j as usize,
            ),
            quick: args.quick,
        };
        return experiment::robustness::run(args.scale, &args.sets, &out, args.quiet, opts);
    }
    if args.seeds.is_some() || args.jobs.is_some() || args.quick {
        // a usage error, like clap's own: exit 2, nothing started
        use clap::CommandFactory;
        Cli::command()
            .error(
                clap::error::ErrorKind::ArgumentConflict,
                format!(
                    "--seeds, --jobs and --quick apply to `experiment robustness` only, not `{}`",
                    args.name
                ),
            )
            .exit();
    }
    experiment::run(
        args.name,
        args.scale,
        &args.sets,
        &out,
        args.quiet,
        &args.free_rates.0,
        &mut |s, dir| {
            preflight::check(s)?;
            processes::run_processes(s, dir, &mut |_| {})
        },
    )
}

fn run_sweep(args: SweepArgs) -> Result<()> {
    use ringswarm::sweep::{self, spec::Spec, Runner};
    let spec = Spec::load(&args.file)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{}", spec.name)));
    // Ctrl-C: the runs under way finish, nothing new starts, the outputs are written
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let pb = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0)
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = |done: usize, total: usize| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    };
    let mut processes_runner = |s: &Scenario, dir: &std::path::Path| {
        preflight::check(s)?;
        processes::run_processes(s, dir, &mut |_| {})
    };
    let runner = match args.engine {
        Engine::Inprocess => Runner::InProcess {
            jobs: args.jobs.map_or_else(
                || std::thread::available_parallelism().map_or(1, |n| n.get()),
                usize::from,
            ),
        },
        Engine::Processes => Runner::Processes(&mut processes_runner),
    };
    let o = sweep::run(&spec, &out, runner, args.force, &stop, &progress)?;
    pb.finish_and_clear();
    println!(
        "sweep {}: {} runs ({} run now, {} from before, {} missing) in {}",
        spec.name,
        o.runs,
        o.ran,
        o.kept,
        o.missing,
        out.display()
    );
    if o.missing > 0 {
        println!("interrupted: run the same command again to finish the missing runs");
    }
    Ok(())
}

fn run_bench(a: BenchArgs) -> Result<()> {
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&format!("bench-{}", a.bench.name())));
    match &a.bench {
        BenchCommand::Lockstep(b) => bench::lockstep::run(b, &out)?,
        BenchCommand::Latency(b) => bench::latency::run(b, &out)?,
        BenchCommand::Scaling(b) => bench::scaling::run(b, &out)?,
        BenchCommand::Engine(b) => bench::engine::run(b, &out)?,
    }
    println!("-> {}", out.display());
    Ok(())
}
