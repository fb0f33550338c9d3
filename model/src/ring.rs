//! Ring geometry: S = [-π, π) and wrapped distances (ARCHITECTURE.md, "The model").
use std::f64::consts::PI;

/// Full turn, 2π.
pub const TAU: f64 = 2.0 * PI;

/// `wrap(z)`: maps any angle to [-π, π).
#[inline]
pub fn wrap(z: f64) -> f64 {
    // fast paths for the common case of a difference of two wrapped angles
    if (-PI..PI).contains(&z) {
        return z;
    }
    if (PI..3.0 * PI).contains(&z) {
        let r = z - TAU;
        return if r >= PI { r - TAU } else { r.max(-PI) };
    }
    if (-3.0 * PI..-PI).contains(&z) {
        let r = z + TAU;
        return if r >= PI { -PI } else { r };
    }
    let r = (z + PI).rem_euclid(TAU) - PI;
    // rem_euclid may round up to exactly TAU for tiny negative inputs.
    if r >= PI {
        r - TAU
    } else {
        r
    }
}

/// Wrapped signed distance d_ij = wrap(x_i − x_j).
#[inline]
pub fn dist(xi: f64, xj: f64) -> f64 {
    wrap(xi - xj)
}

/// Arc length from `from` to `to` going counter-clockwise (positive direction), in [0, 2π).
#[inline]
pub fn ccw(from: f64, to: f64) -> f64 {
    let d = to - from;
    if (0.0..TAU).contains(&d) {
        return d;
    }
    if (-TAU..0.0).contains(&d) {
        let r = d + TAU;
        return if r >= TAU { 0.0 } else { r };
    }
    let r = d.rem_euclid(TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// The paper's initial layout: N agents evenly spaced, x_i = −π + 2π(i + ½)/N.
pub fn evenly_spaced(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| -PI + TAU * (i as f64 + 0.5) / n as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_maps_into_half_open_interval() {
        for k in -5..=5 {
            for z in [-PI, -1.0, 0.0, 1.0, PI - 1e-12, PI] {
                let w = wrap(z + k as f64 * TAU);
                assert!((-PI..PI).contains(&w), "wrap({z}+{k}·2π) = {w}");
            }
        }
        assert_eq!(wrap(PI), -PI);
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((-PI..PI).contains(&wrap(-1e-300)));
    }

    #[test]
    fn ccw_is_positive_arc() {
        assert!((ccw(PI - 0.1, -PI + 0.1) - 0.2).abs() < 1e-12);
        assert!((ccw(0.1, 0.0) - (TAU - 0.1)).abs() < 1e-12);
        assert!(ccw(0.0, 0.0) == 0.0);
    }
}
