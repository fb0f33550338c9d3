//! Sensing by sectors (ARCHITECTURE.md, "iceoryx2 services"): the ring is cut into S equal sectors no narrower than r_s,
//! so an agent's sensing arc [x − r_s, x + r_s] touches at most three of them.
use crate::ring::TAU;
use std::f64::consts::PI;

/// Upper bound on S: beyond this, snapshots get too small to be worth a service each.
pub const MAX_SECTORS: usize = 64;

/// Agents per sector, on average, below which a swarm gets fewer (wider) sectors than r_s
/// allows. A sector costs the world a snapshot and a connection per reader, every reader a
/// receive each tick, and an agent that moves into a new one a subscription (a shared-memory
/// segment on each side); an entry costs a copy and a distance test, a few nanoseconds. So
/// the split pays only when it saves many entries per reader. Measured over processes at
/// Δ = 0.1π on 2 cores, it did not pay at any N up to 1000: 300 agents in 8 sectors cost up
/// to twice the CPU per agent and tick of one sector, and 1000 agents in 7 ticked at
/// 1.05–1.11× the Δ = π tick where one sector ticked at 0.84–0.92× (runs paired round by round).
pub const MIN_AGENTS_PER_SECTOR: usize = 256;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sectors {
    count: usize,
    width: f64,
}

impl Sectors {
    /// S = min(⌊2π / r_s⌋, ⌊N / [`MIN_AGENTS_PER_SECTOR`]⌋) at most [`MAX_SECTORS`], and 1
    /// when that is ≤ 3: each sector is ≥ r_s wide (so the arc touches at most three), a swarm
    /// is not cut finer than pays, and a split into two or three, every one of which each
    /// arc touches, is not made at all.
    ///
    /// ```
    /// use ringswarm_model::sectors::Sectors;
    /// let r_s = 0.1 * std::f64::consts::PI + 0.4; // Δ = 0.1π, margin 4σ
    /// assert_eq!(Sectors::for_swarm(r_s, 5000).count(), 8); // as many as r_s allows
    /// assert_eq!(Sectors::for_swarm(r_s, 1200).count(), 4); // 256 agents each, at least
    /// assert_eq!(Sectors::for_swarm(r_s, 1000).count(), 1); // three would all be read
    /// ```
    pub fn for_swarm(r_s: f64, n_agents: usize) -> Self {
        let count = Self::most_for_radius(r_s).min(n_agents / MIN_AGENTS_PER_SECTOR);
        Self::with_count(if count <= 3 { 1 } else { count })
    }

    /// Exactly `count` sectors (clamped to 1..=[`MAX_SECTORS`]): a scenario that sets
    /// `runtime.sectors` (validated there to be no narrower than r_s).
    pub fn with_count(count: usize) -> Self {
        let count = count.clamp(1, MAX_SECTORS);
        Self {
            count,
            width: TAU / count as f64,
        }
    }

    /// The most sectors a radius allows, ⌊2π / r_s⌋ in 1..=[`MAX_SECTORS`]: each at least r_s
    /// wide.
    pub fn most_for_radius(r_s: f64) -> usize {
        ((TAU / r_s).floor() as usize).clamp(1, MAX_SECTORS)
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// The sector holding x ∈ [−π, π).
    pub fn of(&self, x: f64) -> usize {
        (((x + PI) / self.width).floor() as usize).min(self.count - 1)
    }

    /// The sectors the arc [x − r, x + r] touches (r ≤ width), in ascending order, no repeats.
    pub fn touched(&self, x: f64, r: f64, out: &mut Vec<usize>) {
        out.clear();
        if self.count <= 3 || r >= self.width {
            out.extend(0..self.count);
            return;
        }
        let s = self.of(x);
        let lo = (x + PI) - s as f64 * self.width;
        let hi = self.width - lo;
        let c = self.count;
        if lo < r {
            out.push((s + c - 1) % c);
        }
        out.push(s);
        if hi <= r {
            out.push((s + 1) % c);
        }
        out.sort_unstable();
        out.dedup();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::wrap;

    #[test]
    fn touched_sectors_cover_the_sensing_arc() {
        let r = 0.1 * PI + 0.4;
        let s = Sectors::with_count(Sectors::most_for_radius(r));
        assert!(s.count() >= 4 && TAU / s.count() as f64 >= r);
        let mut out = Vec::new();
        for i in 0..1000 {
            let x = -PI + TAU * i as f64 / 1000.0;
            s.touched(x, r, &mut out);
            for k in -50..=50 {
                let y = wrap(x + r * k as f64 / 50.0);
                assert!(out.contains(&s.of(y)), "x={x} y={y} {out:?}");
            }
        }
    }

    #[test]
    fn sectors_are_no_narrower_than_the_radius_nor_emptier_than_the_minimum() {
        for n in [1, 7, 8, 10, 30, 60, 100, 300, 1000, 10_000] {
            for r in [0.05, 0.3, 0.714, 1.0, 2.0, 3.2, 4.0] {
                let c = Sectors::for_swarm(r, n).count();
                assert!((1..=MAX_SECTORS).contains(&c), "n={n} r={r}: {c}");
                // several sectors only if each is at least r_s wide and has its agents
                assert!(c == 1 || TAU / c as f64 >= r, "n={n} r={r}: {c}");
                assert!(c == 1 || n / c >= MIN_AGENTS_PER_SECTOR, "n={n} r={r}: {c}");
                // never a split every arc reads whole
                assert!(c == 1 || c > 3, "n={n} r={r}: {c}");
            }
        }
        // the cap binds for a narrow radius in a large swarm
        assert_eq!(Sectors::for_swarm(0.01, 100_000).count(), MAX_SECTORS);
    }
}
