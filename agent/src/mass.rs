//! The mass-coordinate relay (DESIGN §4): n_i, the number of agents counter-clockwise between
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
        return nbhd.iter().filter(|n| ccw(x_c, n.x) < behind).count() as i64;
    }
    let ahead = ccw(x_i, x_c);
    if ahead <= r {
        let between = nbhd.iter().filter(|n| ccw(x_i, n.x) < ahead).count() as i64;
        return n_live as i64 - 1 - between;
    }
    match nbhd.left() {
        Some(l) => l.mass.saturating_add(1),
        None => last,
    }
}
