//! `network.delay` on the world's side: a ring buffer of the agents' past published states,
//! from which the sector snapshots show x_j(k − D) and n_j(k − D) (ARCHITECTURE.md, "Network effects").
//!
//! Depth D + 1 per agent: at tick k the slot k mod (D + 1) receives x_j(k) and the slot
//! (k − D) mod (D + 1) is read. An agent's history starts when it becomes live (start-up,
//! joining, rejoining): before it has D ticks of history its oldest recorded state is shown,
//! as a sensor that has seen nothing older would do. A restarted coordinator starts with an
//! empty buffer (it cannot rebuild the past from the agents' latest samples), so the delay
//! ramps in again over D ticks.

/// Past positions and mass estimates of every agent, D + 1 ticks deep.
#[derive(Debug, Clone)]
pub(crate) struct History {
    delay: u64,
    depth: usize,
    xs: Vec<f64>,
    masses: Vec<i64>,
    /// The first recorded tick of each agent's current live spell.
    since: Vec<Option<u64>>,
}

impl History {
    pub(crate) fn new(n: usize, delay: u64) -> Self {
        let depth = delay as usize + 1;
        Self {
            delay,
            depth,
            xs: vec![f64::NAN; n * depth],
            masses: vec![0; n * depth],
            since: vec![None; n],
        }
    }

    /// Records agent `id`'s state at `tick` and returns what its observers perceive at that
    /// tick: (x, n) at tick max(tick − D, first recorded tick).
    pub(crate) fn record(&mut self, id: usize, tick: u64, x: f64, mass: i64) -> (f64, i64) {
        let since = *self.since[id].get_or_insert(tick);
        let slot = |t: u64| id * self.depth + (t % self.depth as u64) as usize;
        let now = slot(tick);
        self.xs[now] = x;
        self.masses[now] = mass;
        let seen = slot(tick.saturating_sub(self.delay).max(since));
        (self.xs[seen], self.masses[seen])
    }

    /// Agent `id` is not live: its history restarts when it is again.
    pub(crate) fn forget(&mut self, id: usize) {
        self.since[id] = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observers_see_the_state_of_d_ticks_ago_and_the_oldest_before_that() {
        let mut h = History::new(2, 3);
        let seen: Vec<f64> = (0..8)
            .map(|k| h.record(1, k, k as f64, k as i64).0)
            .collect();
        assert_eq!(seen, [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(h.record(1, 8, 8.0, 8), (5.0, 5));
        // a rejoining agent starts a new history
        h.forget(1);
        assert_eq!(h.record(1, 20, 2.0, 1), (2.0, 1));
        assert_eq!(h.record(1, 21, 2.1, 1), (2.0, 1));
        // delay 0: the present
        let mut h = History::new(1, 0);
        assert_eq!(h.record(0, 5, 0.5, 3), (0.5, 3));
    }
}
