//! The mass-coordinate relay (ARCHITECTURE.md, "The mass coordinate and the relay"): n_i, the number of agents counter-clockwise between
//! the cut x_c and agent i, estimated from sensed neighbours only.
//!
//! - cut within r_s behind i: count the sensed agents between the cut and i;
//! - cut within r_s ahead of i: N_live − 1 − (sensed agents between i and the cut);
//! - otherwise: the nearest sensed left neighbour's estimate plus one;
//! - nobody sensed on the left: keep the last estimate.
use crate::sensing::Neighbourhood;
use ringswarm_model::ring::ccw;

///
/// The result is clamped to 0..N_live: the neighbours' estimates come over the wire, and a
/// corrupted or stale one must not push n_i off the swarm (nor overflow).
pub fn relay(last: i64, x_i: f64, x_c: f64, n_live: u32, nbhd: &Neighbourhood) -> i64 {
    relay_counted(last, n_live, plan(x_i, x_c, nbhd.radius()), nbhd, None)
}

/// [`relay`] by its [`plan`], with the plan's count already taken (`counted`, e.g. in the
/// sensing pass by [`count_between`] over the same neighbours), or taken here if `None`.
pub(crate) fn relay_counted(
    last: i64,
    n_live: u32,
    plan: Plan,
    nbhd: &Neighbourhood,
    counted: Option<u64>,
) -> i64 {
    let top = (n_live as i64 - 1).max(0);
    let count = |b: Between| counted.map_or_else(|| count(nbhd, b), |c| c as i64);
    let estimate = match plan {
        Plan::Behind(b) => count(b),
        Plan::Ahead(b) => n_live as i64 - 1 - count(b),
        Plan::Left => match nbhd.left() {
            Some(l) => l.mass.saturating_add(1),
            None => last,
        },
    };
    estimate.clamp(0, top)
}

/// The neighbours j with ccw(origin, x_j) < limit: those between the cut and the agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Between {
    pub origin: f64,
    pub limit: f64,
}

/// How the relay estimates n_i, decided by where the cut lies from x_i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Plan {
    /// The cut is within r_s behind: n_i = #{j between the cut and i}.
    Behind(Between),
    /// The cut is within r_s ahead: n_i = N_live − 1 − #{j between i and the cut}.
    Ahead(Between),
    /// Far from the cut: the nearest sensed neighbour behind, plus one.
    Left,
}

impl Plan {
    /// What the plan counts, if it counts.
    pub fn between(&self) -> Option<Between> {
        match *self {
            Plan::Behind(b) | Plan::Ahead(b) => Some(b),
            Plan::Left => None,
        }
    }
}

/// The relay's plan for an agent at x_i with sensing radius r and cut x_c.
pub fn plan(x_i: f64, x_c: f64, r: f64) -> Plan {
    let behind = ccw(x_c, x_i);
    if behind <= r {
        return Plan::Behind(Between {
            origin: x_c,
            limit: behind,
        });
    }
    let ahead = ccw(x_i, x_c);
    if ahead <= r {
        return Plan::Ahead(Between {
            origin: x_i,
            limit: ahead,
        });
    }
    Plan::Left
}

/// How many of the positions `x` are between: #{k: ccw(origin, x_k) < limit}.
#[inline]
pub fn count_between(b: Between, x: &[f64]) -> u64 {
    x.iter()
        .map(|&x| u64::from(ccw(b.origin, x) < b.limit))
        .sum()
}

/// [`count_between`] over the neighbourhood: a sum of ones over its own (vectorised) pass,
/// exact for any count below 2⁵³.
fn count(nbhd: &Neighbourhood, b: Between) -> i64 {
    let [n, ..] = nbhd.sum([0.0; 4], |_, x_j| {
        [
            f64::from(u8::from(ccw(b.origin, x_j) < b.limit)),
            0.0,
            0.0,
            0.0,
        ]
    });
    n as i64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensing::Sensor;
    use ringswarm_proto::msg::SectorEntry;

    /// The relay of agent 0 at `x_i` (radius `r`) sensing `others` = `(id, x, mass)`.
    fn relayed(last: i64, x_i: f64, r: f64, x_c: f64, others: &[(u32, f64, i64)]) -> i64 {
        let entries: Vec<SectorEntry> = others
            .iter()
            .map(|&(id, x, mass)| SectorEntry {
                id,
                flags: 0,
                x,
                mass,
                v_world: 0.0,
            })
            .collect();
        let nbhd = Sensor::new(0, r, 20).neighbours(x_i, &entries);
        relay(last, x_i, x_c, 20, &nbhd)
    }

    #[test]
    fn the_cut_behind_counts_the_agents_between() {
        // cut at 0, agent at 0.3, sensed agents at 0.1, 0.2 (between) and 0.4 (ahead)
        let others = [(1, 0.1, 7), (2, 0.2, 7), (3, 0.4, 7)];
        assert_eq!(relayed(99, 0.3, 0.5, 0.0, &others), 2);
    }

    #[test]
    fn the_cut_ahead_counts_from_the_top() {
        // cut at 0, agent at −0.3 (just before the cut, going ccw): N − 1 − agents between
        let others = [(1, -0.2, 7), (2, -0.1, 7), (3, -0.5, 7)];
        assert_eq!(relayed(0, -0.3, 0.5, 0.0, &others), 20 - 1 - 2);
    }

    #[test]
    fn far_from_the_cut_the_left_neighbour_relays() {
        let far = -std::f64::consts::PI;
        // cut at π (fixed), agent at 0: nearest sensed agent behind it (d > 0) is at −0.1
        let others = [(1, -0.1, 8), (2, -0.3, 6), (3, 0.2, 10)];
        assert_eq!(relayed(0, 0.0, 0.5, far, &others), 9);
        // nobody behind: the last estimate stays
        assert_eq!(relayed(5, 0.0, 0.5, far, &[(3, 0.2, 10)]), 5);
    }

    #[test]
    fn estimates_stay_on_the_swarm() {
        let far = -std::f64::consts::PI;
        // a neighbour claiming N (possible on the wire: 0..=N passes the sensor) → clamped
        assert_eq!(relayed(0, 0.0, 0.5, far, &[(1, -0.1, 20)]), 19);
        // a stale own estimate out of range is clamped too
        assert_eq!(relayed(i64::MAX, 0.0, 0.5, far, &[]), 19);
        assert_eq!(relayed(-5, 0.0, 0.5, far, &[]), 0);
        let nbhd = Sensor::new(0, 0.5, 20).neighbours(0.0, &[]);
        assert_eq!(relay(3, 0.0, far, 0, &nbhd), 0);
    }
}
