//! ringswarm: continuification control of a swarm on a ring, as a library.
//!
//! What the `ringswarm` CLI, the tests and other programs call; process supervision (running a
//! scenario as N agent processes and a coordinator) stays in the CLI, which hands it to the
//! experiments that need it as a [`experiment::ProcessRunner`].
//!
//! - [`engine`]: the in-process engine (`--engine inprocess`): the agents' and the world's own
//!   logic over the in-memory bus, deterministic, the oracle of every equivalence test;
//! - [`mod@reference`]: the centralised paper-grid controller (`controller = "paper-grid"`);
//! - [`experiment`]: the paper's experiments and the network ones, their tables and plots;
//! - [`fault`]: the `--fault` grammar and the planner of a run's timed signals;
//! - [`effects`]: what each injected fault did, read from the run's monitor series;
//! - [`report`]: the `summary.json` record and the series behind the CSV and plots;
//! - [`sweep`]: grids over scenario keys × seeds, with per-case statistics;
//! - [`provenance`]: what every output directory records of the build and the scenario;
//! - [`output`]: writing a run's outputs; [`plot`]: the plots (PNG and SVG);
//! - [`schema`]: the JSON Schemas of `summary.json` and `results.json`.
//!
//! # Example
//!
//! The default scenario with 20 agents for half a time unit, in-process, with the
//! overrides `ringswarm run --set` takes:
//!
//! ```
//! use ringswarm::engine::run_inprocess;
//! use ringswarm_proto::scenario::Scenario;
//!
//! let sets = ["swarm.agents=20", "plant.t_final=0.5", "runtime.engine=inprocess"]
//!     .map(String::from);
//! let scenario = Scenario::from_sources(None, &sets)?;
//! let run = run_inprocess(&scenario, &mut |_progress| {})?;
//! assert_eq!(run.summary.agents, 20);
//! assert_eq!(run.summary.ticks, 500);
//! // KL falls from its evenly spaced start, ln I₀(4) ≈ 2.425, as the swarm gathers
//! assert!(run.summary.final_kl < run.timeseries[0].kl);
//! println!("final KL {:.4}", run.summary.final_kl);
//! # Ok::<(), anyhow::Error>(())
//! ```
pub mod effects;
pub mod engine;
pub mod experiment;
pub mod fault;
pub mod output;
pub mod plot;
pub mod provenance;
pub mod reference;
pub mod report;
pub mod schema;
pub mod sweep;
