//! What an agent's sensors report: the neighbours within r_s, and nothing else.
//!
//! [`Neighbourhood`] has private fields and one constructor, [`Neighbourhood::sense`], which
//! keeps only entries with |d_ij| ≤ r_s: the controller's input is local by construction.
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::ring::dist;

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

#[derive(Debug, Clone, PartialEq)]
pub struct Neighbourhood {
    radius: f64,
    neighbours: Vec<Neighbour>,
}

impl Neighbourhood {
    /// Filters sensed entries to those within `radius` of `x_i`, excluding agent `id` itself,
    /// keeping the snapshots' order (ascending sector, then id: canonical, so every engine sums
    /// in the same order).
    pub fn sense<'a>(
        id: u32,
        x_i: f64,
        radius: f64,
        entries: impl IntoIterator<Item = &'a SectorEntry>,
    ) -> Self {
        Self {
            radius,
            neighbours: Vec::new(),
        }
        .sense_reusing(id, x_i, radius, entries)
    }

    /// [`Neighbourhood::sense`] into the storage of a previous neighbourhood (no allocation
    /// per tick); the old contents are discarded.
    pub fn sense_reusing<'a>(
        mut self,
        id: u32,
        x_i: f64,
        radius: f64,
        entries: impl IntoIterator<Item = &'a SectorEntry>,
    ) -> Self {
        self.neighbours.clear();
        self.radius = radius;
        self.neighbours
            .extend(entries.into_iter().filter(|e| e.id != id).filter_map(|e| {
                let d = dist(x_i, e.x);
                (d.abs() <= radius).then_some(Neighbour {
                    id: e.id,
                    x: e.x,
                    d,
                    mass: e.mass,
                })
            }));
        self
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn iter(&self) -> impl Iterator<Item = &Neighbour> {
        self.neighbours.iter()
    }

    pub fn len(&self) -> usize {
        self.neighbours.len()
    }

    pub fn is_empty(&self) -> bool {
        self.neighbours.is_empty()
    }

    /// The nearest sensed neighbour behind i (clockwise side, d_ij > 0), if any.
    pub fn left(&self) -> Option<&Neighbour> {
        self.neighbours
            .iter()
            .filter(|n| n.d > 0.0)
            .min_by(|a, b| a.d.total_cmp(&b.d))
    }
}
