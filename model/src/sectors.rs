//! Sensing by sectors (ARCHITECTURE.md, "iceoryx2 services"): the ring is cut into S equal sectors no narrower than r_s,
//! so an agent's sensing arc [x − r_s, x + r_s] touches at most three of them.
use crate::ring::TAU;
use std::f64::consts::PI;

/// Upper bound on S: beyond this, snapshots get too small to be worth a service each.
pub const MAX_SECTORS: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sectors {
    count: usize,
    width: f64,
}

impl Sectors {
    /// S = ⌊2π / r_s⌋ (at least 1, at most [`MAX_SECTORS`]): each sector is ≥ r_s wide.
    pub fn for_radius(r_s: f64) -> Self {
        let count = ((TAU / r_s).floor() as usize).clamp(1, MAX_SECTORS);
        Self {
            count,
            width: TAU / count as f64,
        }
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
        let s = Sectors::for_radius(r);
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
}
