//! What an agent's sensors report: its own entry (for the plant) and the neighbours within r_s
//! (for the law), and nothing else (ARCHITECTURE.md: knowledge).
//!
//! A [`Sensor`] owns r_s and is the only way to build a [`Neighbourhood`]: the world's sector
//! entries go in, the agent's own entry is split off (its world velocity is nature's, read by
//! the plant only, and never reaches the law), every entry is checked (finite position on the
//! ring, a mass coordinate in 0..=N, a finite world velocity), and only neighbours with
//! |d_ij| ≤ r_s come out. The law's input is therefore local by construction.
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::ring::dist;
use std::f64::consts::PI;

/// One sensed neighbour j ≠ i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub id: u32,
    /// x_j.
    pub x: f64,
    /// d_ij = wrap(x_i − x_j).
    pub d: f64,
    /// j's published mass-coordinate estimate.
    pub mass: i64,
}

/// The neighbours within r_s of the agent, in the snapshots' order (ascending sector, then id:
/// canonical, so every engine sums in the same order). Built only by [`Sensor::neighbours`].
///
/// Stored as a struct of arrays: the law's inner loop streams the offsets d_ij (and, near the
/// cut, the positions x_j) from contiguous slices ([`Neighbourhood::offsets`],
/// [`Neighbourhood::positions`]); the relay reads the rest through [`Neighbourhood::iter`].
/// The arrays keep their high-water length (only the first `len` entries are live), so the
/// sensor writes every entry unconditionally and advances by whether it is kept: one
/// predictable loop instead of a branch and four pushes per entry.
#[derive(Debug, Clone)]
pub struct Neighbourhood {
    radius: f64,
    len: usize,
    /// Index of the nearest neighbour behind i (d_ij > 0), found while sensing.
    left: Option<usize>,
    ids: Vec<u32>,
    xs: Vec<f64>,
    ds: Vec<f64>,
    masses: Vec<i64>,
}

impl PartialEq for Neighbourhood {
    /// Equal when they hold the same neighbours with the same radius (storage beyond the live
    /// entries does not count).
    fn eq(&self, other: &Self) -> bool {
        self.radius == other.radius
            && self.left == other.left
            && self.ids() == other.ids()
            && self.positions() == other.positions()
            && self.offsets() == other.offsets()
            && self.masses() == other.masses()
    }
}

impl Neighbourhood {
    fn empty(radius: f64) -> Self {
        Self {
            radius,
            len: 0,
            left: None,
            ids: Vec::new(),
            xs: Vec::new(),
            ds: Vec::new(),
            masses: Vec::new(),
        }
    }

    /// Room for `n` entries written unconditionally (grows once, then no allocation per tick).
    fn make_room(&mut self, n: usize) {
        if self.ids.len() < n {
            self.ids.resize(n, 0);
            self.xs.resize(n, 0.0);
            self.ds.resize(n, 0.0);
            self.masses.resize(n, 0);
        }
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The neighbours, by value, in canonical order.
    pub fn iter(&self) -> impl Iterator<Item = Neighbour> + '_ {
        (0..self.len).map(|k| self.get(k))
    }

    fn get(&self, k: usize) -> Neighbour {
        Neighbour {
            id: self.ids[k],
            x: self.xs[k],
            d: self.ds[k],
            mass: self.masses[k],
        }
    }

    fn ids(&self) -> &[u32] {
        &self.ids[..self.len]
    }

    fn masses(&self) -> &[i64] {
        &self.masses[..self.len]
    }

    /// d_ij of every neighbour, in canonical order.
    pub fn offsets(&self) -> &[f64] {
        &self.ds[..self.len]
    }

    /// x_j of every neighbour, in canonical order (index-aligned with [`Self::offsets`]).
    pub fn positions(&self) -> &[f64] {
        &self.xs[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest sensed neighbour behind i (clockwise side, d_ij > 0), if any (the first of
    /// equally near ones).
    pub fn left(&self) -> Option<Neighbour> {
        self.left.map(|k| self.get(k))
    }
}

/// What the world reports about the agent itself: its world velocity (for the plant) and, for
/// a restarted agent, where its body is and its last mass coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnEntry {
    pub x: f64,
    pub mass: i64,
    /// w Σ_j f(d_ij) + d(x_i, t): nature's, for the plant.
    pub v_world: f64,
}

/// Why an entry was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadEntry {
    /// x not finite or outside [−π, π).
    Position,
    /// Mass coordinate outside 0..=N.
    Mass,
    /// The own entry's world velocity is not finite.
    Velocity,
}

/// An agent's sensors: its id, N and the sensing radius r_s = Δ + mσ.
#[derive(Debug, Clone)]
pub struct Sensor {
    id: u32,
    radius: f64,
    n_agents: i64,
    rejected: u64,
}

impl Sensor {
    pub fn new(id: u32, radius: f64, n_agents: usize) -> Self {
        Self {
            id,
            radius,
            n_agents: n_agents as i64,
            rejected: 0,
        }
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Entries refused so far (each counted once, in the tick it was read).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    fn check(&self, e: &SectorEntry) -> Result<(), BadEntry> {
        if !(e.x.is_finite() && (-PI..PI).contains(&e.x)) {
            return Err(BadEntry::Position);
        }
        if !(0..=self.n_agents).contains(&e.mass) {
            return Err(BadEntry::Mass);
        }
        Ok(())
    }

    /// The agent's own entry, if present and sound (a corrupted one is counted and treated as
    /// missing: the agent then holds its position).
    pub fn own(&mut self, entries: &[SectorEntry]) -> Option<OwnEntry> {
        let e = entries.iter().find(|e| e.id == self.id)?;
        let ok = self.check(e).and_then(|()| {
            e.v_world
                .is_finite()
                .then_some(())
                .ok_or(BadEntry::Velocity)
        });
        match ok {
            Ok(()) => Some(OwnEntry {
                x: e.x,
                mass: e.mass,
                v_world: e.v_world,
            }),
            Err(why) => {
                self.rejected += 1;
                tracing::warn!(agent = self.id, "own sector entry refused ({why:?}): {e:?}");
                None
            }
        }
    }

    /// The neighbours within r_s of `x_i` among `entries` (the own entry excluded, corrupted
    /// ones counted and dropped), into the storage of `reuse` (no allocation per tick).
    ///
    /// Per entry: the check (x ∈ [−π, π), which also refuses NaN and ±∞; n_j ∈ 0..=N), then
    /// d_ij = wrap(x_i − x_j), kept iff |d_ij| ≤ r_s and j ≠ i. The nearest neighbour behind i
    /// (smallest d_ij > 0, the first of equals) is tracked on the way, for the relay.
    pub fn neighbours(
        &mut self,
        x_i: f64,
        entries: &[SectorEntry],
        reuse: Option<Neighbourhood>,
    ) -> Neighbourhood {
        let mut n = reuse.unwrap_or_else(|| Neighbourhood::empty(self.radius));
        n.radius = self.radius;
        n.make_room(entries.len());
        let (me, radius, top) = (self.id, self.radius, self.n_agents.max(0) as u64);
        let mut len = 0;
        let mut left = None;
        let mut left_d = f64::INFINITY;
        let (ids, xs) = (&mut n.ids[..entries.len()], &mut n.xs[..entries.len()]);
        let (ds, masses) = (&mut n.ds[..entries.len()], &mut n.masses[..entries.len()]);
        for e in entries {
            // non-short-circuit: one test, no branch per condition
            let sound = (e.x >= -PI) & (e.x < PI) & ((e.mass as u64) <= top);
            if !sound {
                if let (true, Err(why)) = (e.id != me, self.check(e)) {
                    self.rejected += 1;
                    tracing::debug!(agent = me, "sector entry refused ({why:?}): {e:?}");
                }
                continue;
            }
            let d = dist(x_i, e.x);
            let keep = (d.abs() <= radius) & (e.id != me);
            // len ≤ the entry's index < entries.len(): always in bounds
            ids[len] = e.id;
            xs[len] = e.x;
            ds[len] = d;
            masses[len] = e.mass;
            let nearer = keep & (d > 0.0) & (d < left_d);
            if nearer {
                left_d = d;
                left = Some(len);
            }
            len += usize::from(keep);
        }
        n.len = len;
        n.left = left;
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(id: u32, x: f64, mass: i64) -> SectorEntry {
        SectorEntry {
            id,
            flags: 0,
            x,
            mass,
            v_world: 0.5,
        }
    }

    #[test]
    fn only_neighbours_within_the_radius_and_never_the_own_entry() {
        let mut s = Sensor::new(0, 0.5, 10);
        let es = [
            entry(0, 0.0, 0),
            entry(1, 0.3, 1),
            entry(2, -0.5, 2),
            entry(3, 0.51, 3),
            entry(4, 3.0, 4),
        ];
        let n = s.neighbours(0.0, &es, None);
        let ids: Vec<u32> = n.iter().map(|n| n.id).collect();
        assert_eq!(ids, vec![1, 2]);
        assert!(n.iter().all(|nb| nb.d.abs() <= s.radius()));
        assert_eq!(s.own(&es).map(|o| o.v_world), Some(0.5));
        // across the wrap: x = 3.0 and x = −3.0 are 0.28 apart
        let n = s.neighbours(-3.0, &es, Some(n));
        assert_eq!(n.iter().map(|n| n.id).collect::<Vec<_>>(), vec![4]);
        assert_eq!(s.rejected(), 0);
    }

    #[test]
    fn corrupted_entries_are_counted_and_never_sensed() {
        let mut s = Sensor::new(0, 3.2, 10);
        let es = [
            entry(1, f64::NAN, 1),
            entry(2, 4.0, 2),
            entry(3, -PI, 3),
            entry(4, 0.1, -1),
            entry(5, 0.1, 11),
            entry(6, f64::INFINITY, 6),
            entry(7, 0.2, 7),
        ];
        let n = s.neighbours(0.0, &es, None);
        // −π is on the ring; everything else but 7 is refused
        assert_eq!(n.iter().map(|n| n.id).collect::<Vec<_>>(), vec![3, 7]);
        assert_eq!(s.rejected(), 5);
        let mut bad_own = entry(0, 0.0, 0);
        bad_own.v_world = f64::NAN;
        assert_eq!(s.own(&[bad_own]), None);
        assert_eq!(s.rejected(), 6);
        assert_eq!(s.own(&[]), None);
        assert_eq!(s.rejected(), 6);
    }

    #[test]
    fn reused_storage_never_leaks_and_left_is_the_nearest_behind() {
        let mut s = Sensor::new(0, 1.0, 10);
        let many: Vec<SectorEntry> = (1..9).map(|i| entry(i, 0.1 * i as f64, 1)).collect();
        let n = s.neighbours(0.0, &many, None);
        assert_eq!(n.len(), 8);
        // fewer entries into the same storage: only the new ones are live
        let few = [
            entry(1, -0.2, 1),
            entry(2, -0.1, 2),
            entry(3, -0.1, 3),
            entry(4, 0.3, 4),
        ];
        let n = s.neighbours(0.0, &few, Some(n));
        assert_eq!(n.len(), 4);
        assert_eq!(n, s.neighbours(0.0, &few, None));
        // d = x_i − x_j > 0 behind: ids 2 and 3 are equally near, the first one wins
        assert_eq!(n.left().map(|l| l.id), Some(2));
        let ahead = s.neighbours(0.0, &few[3..], Some(n));
        assert_eq!(ahead.left(), None);
    }
}
