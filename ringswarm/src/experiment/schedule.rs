//! The order in which `run_cases` hands cases to its workers: longest first (LPT), so that the
//! cores run out of work together instead of one finishing a long case alone at the end.
//!
//! A case's cost is modelled per tick from what dominates it (BENCHMARKS.md, "The
//! in-process engine (`bench engine`)"; constants fitted to the count-scale `experiment all`, N = 100):
//!
//! ```text
//!   local:      N (A + B N min(1, r/π))      r the sensing radius Δ + margin·σ
//!   paper-grid: C M log₂ M + D N             M the grid of the reference
//! ```
//!
//! in µs of CPU per tick, times t_f/dt ticks. Only the order matters: a wrong constant costs
//! some balance at the end of the run, never a result (each case's result is its own).
use ringswarm_proto::scenario::{ControllerKind, Scenario};
use std::f64::consts::PI;

/// Per-agent cost of the local law's tick outside sensing (world, relay, coordinator), µs.
const A: f64 = 0.23;
/// Per sensed neighbour, µs.
const B: f64 = 0.0016;
/// Per M log₂ M of the reference's FFTs and grid loops, µs.
const C: f64 = 4.6e-4;
/// Per agent of a reference tick (binning, world, interpolation), µs.
const D: f64 = 0.03;

/// Modelled CPU µs of a whole case.
pub fn cost(s: &Scenario) -> f64 {
    let ticks = s.plant.t_final / s.plant.dt;
    let n = s.swarm.agents as f64;
    let per_tick = match s.control.controller {
        ControllerKind::Local => n * (A + B * n * (s.sensing_radius() / PI).min(1.0)),
        ControllerKind::PaperGrid => {
            let m = s.runtime.grid as f64;
            C * m * m.log2() + D * n
        }
    };
    ticks * per_tick
}

/// Indices of `scenarios`, most expensive first (ties in their given order).
pub fn longest_first<'a>(scenarios: impl IntoIterator<Item = &'a Scenario>) -> Vec<usize> {
    let costs: Vec<f64> = scenarios.into_iter().map(cost).collect();
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]));
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case(controller: ControllerKind, delta: f64, agents: usize) -> Scenario {
        let mut s = Scenario::default();
        s.control.controller = controller;
        s.control.delta = delta;
        s.swarm.agents = agents;
        s.runtime.grid = 2048;
        s
    }

    #[test]
    fn wider_sensing_and_more_agents_come_first() {
        let cases = [
            case(ControllerKind::PaperGrid, PI, 100),
            case(ControllerKind::Local, 0.1 * PI, 100),
            case(ControllerKind::Local, PI, 100),
            case(ControllerKind::Local, 0.1 * PI, 1000),
        ];
        assert_eq!(longest_first(&cases), vec![3, 2, 1, 0]);
        // equal costs keep their order
        let same = [cases[1].clone(), cases[1].clone()];
        assert_eq!(longest_first(&same), vec![0, 1]);
    }
}
