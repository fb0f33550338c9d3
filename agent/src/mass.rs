//! The mass-coordinate relay (ARCHITECTURE.md: mass coordinate): n_i, the number of agents counter-clockwise between
//! the cut x_c and agent i, estimated from sensed neighbours only.
//!
//! - cut within r_s behind i: count the sensed agents between the cut and i;
//! - cut within r_s ahead of i: N_live − 1 − (sensed agents between i and the cut);
//! - otherwise: the nearest sensed left neighbour's estimate plus one;
//! - nobody sensed on the left: keep the last estimate.
use crate::sensing::Neighbourhood;
use ringswarm_proto::ring::ccw;

///
/// The result is clamped to 0..N_live: the neighbours' estimates come over the wire, and a
/// corrupted or stale one must not push n_i off the swarm (nor overflow).
pub fn relay(last: i64, x_i: f64, x_c: f64, n_live: u32, nbhd: &Neighbourhood) -> i64 {
    let top = (n_live as i64 - 1).max(0);
    estimate(last, x_i, x_c, n_live, nbhd).clamp(0, top)
}

fn estimate(last: i64, x_i: f64, x_c: f64, n_live: u32, nbhd: &Neighbourhood) -> i64 {
    let r = nbhd.radius();
    let behind = ccw(x_c, x_i);
    if behind <= r {
        return count(nbhd, |x_j| ccw(x_c, x_j) < behind);
    }
    let ahead = ccw(x_i, x_c);
    if ahead <= r {
        let between = count(nbhd, |x_j| ccw(x_i, x_j) < ahead);
        return n_live as i64 - 1 - between;
    }
    match nbhd.left() {
        Some(l) => l.mass.saturating_add(1),
        None => last,
    }
}

/// How many neighbours' positions pass `test`: a sum of ones over the neighbourhood's own
/// (vectorised) pass, exact for any count below 2⁵³.
fn count(nbhd: &Neighbourhood, test: impl Fn(f64) -> bool) -> i64 {
    let [n, ..] = nbhd.sum([0.0; 4], |_, x_j| {
        [f64::from(u8::from(test(x_j))), 0.0, 0.0, 0.0]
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
