//! The library's API in one program: a scenario from a file and `KEY=VALUE` overrides (as
//! `ringswarm run --set`), the in-process engine, and the run's metrics.
//!
//! `cargo run --release -p ringswarm --example run_scenario -- [SCENARIO.toml] [KEY=VALUE]…`,
//! e.g. `… -- control.kp=100 control.delta=0.4pi swarm.initial=random-uniform`. Prints KL,
//! L² and W₁ every half time unit and the final metrics; exit 2 (the key and its allowed
//! range on stderr) for a bad key or value.
use ringswarm::engine::run_inprocess;
use ringswarm_proto::scenario::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut file: Option<PathBuf> = None;
    let mut sets = Vec::new();
    for arg in std::env::args().skip(1) {
        if arg.contains('=') {
            sets.push(arg);
        } else if file.is_none() {
            file = Some(PathBuf::from(arg));
        } else {
            eprintln!("error: `{arg}`: one scenario file at most, then KEY=VALUE overrides");
            return ExitCode::from(2);
        }
    }
    let scenario = match Scenario::from_sources(file.as_deref(), &sets) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let rec = match run_inprocess(&scenario, &mut |_| {}) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    println!("{:>6}  {:>10}  {:>10}  {:>10}", "t", "KL", "L2", "W1");
    for o in rec.timeseries.iter().step_by(5) {
        println!(
            "{:>6.2}  {:>10.6}  {:>10.6}  {:>10.6}",
            o.t, o.kl, o.l2, o.w1
        );
    }
    let s = &rec.summary;
    println!(
        "{}: N = {}, K_p = {}, Δ = {:.4} rad: final KL {:.6}, L2 {:.6}, W1 {:.6}, settling time {}, \
         {} ticks in {:.2} s",
        s.scenario,
        s.agents,
        scenario.control.kp,
        scenario.control.delta,
        s.final_kl,
        s.final_l2,
        s.final_w1,
        s.settling_time
            .map_or_else(|| "none".to_string(), |t| format!("{t:.1}")),
        s.ticks,
        s.wall_s
    );
    ExitCode::SUCCESS
}
