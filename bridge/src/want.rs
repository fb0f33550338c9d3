//! Which sectors a remote host needs: the union, over its agents' newest positions, of the
//! sectors an agent subscribes to ahead (its own sector and both neighbours, all of them when
//! S ≤ 3) — the same rule as the agent's iceoryx2 link, so the host receives every sector its
//! agents can read at the next tick and nothing else (the sensing rule across hosts).
use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

/// Every sector, as a set (S ≤ 64).
pub fn all(sectors: usize) -> u64 {
    if sectors >= 64 {
        u64::MAX
    } else {
        (1u64 << sectors) - 1
    }
}

/// The sectors an agent at `x` subscribes to ahead: with width w = 2π/S, own = ⌊(x + π)/w⌋,
/// the set {own − 1, own, own + 1} (mod S).
pub fn around(x: f64, sectors: usize) -> u64 {
    if sectors <= 3 || !x.is_finite() {
        return all(sectors);
    }
    let width = TAU / sectors as f64;
    let own = (((x + PI) / width).floor().max(0.0) as usize).min(sectors - 1);
    [(own + sectors - 1) % sectors, own, (own + 1) % sectors]
        .iter()
        .fold(0, |m, &s| m | (1u64 << s))
}

/// The host's agents' newest positions, and the union of their sets.
#[derive(Debug, Clone, Default)]
pub(crate) struct Want {
    sectors: usize,
    per_agent: BTreeMap<u32, u64>,
}

impl Want {
    pub fn new(sectors: usize) -> Self {
        Self {
            sectors,
            per_agent: BTreeMap::new(),
        }
    }

    /// Agent `id` published position `x`; a joining agent that lost its position (`None`)
    /// reads every sector until it finds itself.
    pub fn saw(&mut self, id: u32, x: Option<f64>) {
        let set = match x {
            Some(x) => around(x, self.sectors),
            None => all(self.sectors),
        };
        self.per_agent.insert(id, set);
    }

    pub fn forget(&mut self, id: u32) {
        self.per_agent.remove(&id);
    }

    pub fn set(&self) -> u64 {
        self.per_agent.values().fold(0, |m, s| m | s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_wrap_and_small_rings_take_all() {
        assert_eq!(around(0.0, 3), 0b111);
        // S = 8: x just above −π is in sector 0, neighbours 7 and 1
        assert_eq!(around(-PI + 1e-9, 8), (1 << 7) | 0b11);
        assert_eq!(around(PI - 1e-9, 8), (1 << 6) | (1 << 7) | 1);
        let mut w = Want::new(8);
        w.saw(1, Some(-PI + 1e-9));
        w.saw(2, Some(0.1));
        assert_eq!(w.set(), (1 << 7) | 0b11 | (1 << 3) | (1 << 4) | (1 << 5));
        w.forget(1);
        assert_eq!(w.set(), (1 << 3) | (1 << 4) | (1 << 5));
        w.saw(3, None);
        assert_eq!(w.set(), 0xff);
        assert_eq!(all(64), u64::MAX);
    }
}
