//! The world: what nature does to each agent (ARCHITECTURE.md, "The model", "What each process may know").
//!
//! v_i^world = w Σ_{j≠i} f(d_ij) + d(x_i, t), with the Morse kernel
//! f(d) = sign(d)(e^{−|d|} − G e^{−|d|/L}) a difference of two exponentials: Σ_j f(d_ij) =
//! S_i(1) − G·S_i(L), each S_i(ℓ) = Σ_{j≠i} sign(d_ij) e^{−|d_ij|/ℓ} summed exactly in
//! O(N log N) by [`RingSum`] (sort, then stable recurrences). The result depends only
//! on the positions (sorted by value, ties by index), so every engine gets the same bits.

use ringswarm_model::kernel::Morse;
use ringswarm_model::ring_sum::RingSum;
use ringswarm_proto::scenario::Scenario;
use std::sync::Mutex;

#[derive(Debug)]
pub struct World {
    f: Morse,
    w: f64,
    d_hat: f64,
    t_on: f64,
    /// Sort order and sums reused across ticks (no allocation per tick in steady state).
    scratch: Mutex<RingSum>,
}

impl Clone for World {
    fn clone(&self) -> Self {
        Self {
            f: self.f,
            w: self.w,
            d_hat: self.d_hat,
            t_on: self.t_on,
            scratch: Mutex::new(RingSum::default()),
        }
    }
}

impl World {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            f: Morse::new(scenario.plant.kernel.g, scenario.plant.kernel.l),
            w: scenario.w(),
            d_hat: scenario.disturbance.amplitude,
            t_on: scenario.disturbance.t_on,
            scratch: Mutex::new(RingSum::default()),
        }
    }

    /// d(x, t) = d̂·step(t − t_on), uniform in x.
    pub fn disturbance(&self, _x: f64, t: f64) -> f64 {
        if t >= self.t_on {
            self.d_hat
        } else {
            0.0
        }
    }

    /// World velocities for agents at `positions` (each in [−π, π)) at time t, into `out`:
    /// v_i = w (S_i(1) − G S_i(L)) + d(x_i, t), O(N log N) and exact to rounding for any
    /// L > 0 (every factor of the recurrences is ≤ 1, so nothing overflows).
    pub fn velocities(&self, positions: &[f64], t: f64, out: &mut Vec<f64>) {
        out.clear();
        out.resize(positions.len(), 0.0);
        // a poisoned lock only means another thread panicked mid-sum: the buffers are
        // rebuilt from scratch by `sort` anyway
        let mut sum = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        sum.sort(positions);
        sum.add_scales([(1.0, 1.0), (self.f.l, -self.f.g)], out);
        for (v, &x) in out.iter_mut().zip(positions) {
            *v = self.w * *v + self.disturbance(x, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// splitmix64: a dependency-free deterministic stream of uniforms in [0, 1).
    fn uniforms(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) as f64 / 2f64.powi(64)
        }
    }

    fn world(g: f64, l: f64) -> World {
        let mut s = Scenario::default();
        s.plant.kernel.g = g;
        s.plant.kernel.l = l;
        World::new(&s)
    }

    /// Checks `world.velocities` against the naive O(N²) Σ_{j≠i} f(x_i − x_j): the error
    /// relative to Σ_j |f(d_ij)| (the scale of the sum's own rounding) must be ≤ 1e-10.
    fn check(xs: &[f64], g: f64, l: f64, what: &str) {
        let world = world(g, l);
        let mut v = Vec::new();
        world.velocities(xs, 0.0, &mut v);
        let f = Morse::new(g, l);
        let mut worst = 0.0f64;
        for (i, &xi) in xs.iter().enumerate() {
            let (mut naive, mut mag) = (0.0, 0.0);
            for (j, &xj) in xs.iter().enumerate() {
                if j != i {
                    let t = f.f(xi - xj);
                    naive += t;
                    mag += t.abs();
                }
            }
            assert!(v[i].is_finite(), "{what}, L = {l}, agent {i}: {}", v[i]);
            let rel = (naive - v[i]).abs() / mag.max(1e-300);
            worst = worst.max(rel);
            assert!(
                rel <= 1e-10,
                "{what}, L = {l}, agent {i} at {xi:e}: naive {naive:e} vs {:e} (rel {rel:e})",
                v[i]
            );
        }
        assert!(worst.is_finite());
    }

    fn layouts() -> Vec<(&'static str, Vec<f64>)> {
        let mut u = uniforms(7);
        let random: Vec<f64> = (0..400).map(|_| -PI + 2.0 * PI * u()).collect();
        let mut clustered = Vec::new();
        for c in [-PI, -1.0, 0.0, 0.5, PI - 1e-9] {
            for k in 0..40 {
                // 1e-12 apart, a few exact duplicates, all wrapped onto [−π, π)
                let x = c + (k / 2) as f64 * 1e-12;
                clustered.push(if x >= PI { x - 2.0 * PI } else { x });
            }
        }
        clustered.extend((0..30).map(|k| PI - 1e-12 * (k + 1) as f64));
        clustered.extend((0..30).map(|k| -PI + 1e-12 * k as f64));
        clustered.extend((0..60).map(|_| 0.3 + 0.2 * u()));
        // all agents within an arc shorter than π (the windows empty out) and antipodes
        let arc: Vec<f64> = (0..100).map(|_| -0.2 + 1.5 * u()).collect();
        let antipodes = vec![-PI, 0.0, -PI / 2.0, PI / 2.0, 1.0, 1.0 - PI, 2.0, 2.0 - PI];
        let evenly = ringswarm_model::ring::evenly_spaced(257);
        vec![
            ("random", random),
            ("clustered", clustered),
            ("arc", arc),
            ("antipodes", antipodes),
            ("evenly spaced", evenly),
        ]
    }

    #[test]
    fn velocities_equal_the_naive_pairwise_sum() {
        for (what, xs) in layouts() {
            for (g, l) in [(0.5, 0.5), (0.1, 0.1), (0.9, 0.9), (2.0, 3.0), (0.5, 10.0)] {
                check(&xs, g, l, what);
            }
        }
    }

    #[test]
    fn one_pass_over_both_scales_gives_the_bits_of_one_pass_each() {
        // the world's two scales fused must equal them summed one after the other, bit for bit
        for (what, xs) in layouts() {
            for (g, l) in [(0.5, 0.5), (2.0, 3.0), (0.5, 0.005)] {
                let mut sum = RingSum::default();
                sum.sort(&xs);
                let mut fused = vec![0.0; xs.len()];
                sum.add_scales([(1.0, 1.0), (l, -g)], &mut fused);
                let mut apart = vec![0.0; xs.len()];
                sum.add_scales([(1.0, 1.0)], &mut apart);
                sum.add_scales([(l, -g)], &mut apart);
                for (i, (a, b)) in fused.iter().zip(&apart).enumerate() {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "{what}, G = {g}, L = {l}, agent {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn sharp_attraction_stays_finite_and_exact() {
        // L = 0.005: e^{π/L} = e^{628} would overflow any prefix-sum form; the recurrences
        // only multiply factors ≤ 1
        for (what, xs) in layouts() {
            for l in [1e-3, 0.005, 0.0105] {
                check(&xs, 0.5, l, what);
            }
        }
    }

    #[test]
    fn same_bits_whatever_the_input_order() {
        let (_, xs) = &layouts()[1];
        let world = world(0.5, 0.5);
        let mut v = Vec::new();
        world.velocities(xs, 0.0, &mut v);
        // reversed input: every agent's velocity is the same f64, bit for bit
        let rev: Vec<f64> = xs.iter().rev().copied().collect();
        let mut w = Vec::new();
        world.velocities(&rev, 0.0, &mut w);
        for (i, vi) in v.iter().enumerate() {
            assert_eq!(vi.to_bits(), w[xs.len() - 1 - i].to_bits(), "agent {i}");
        }
        // and again with the kept permutation of the last call
        let mut again = Vec::new();
        world.velocities(xs, 0.0, &mut again);
        assert_eq!(v, again);
    }

    #[test]
    fn disturbance_and_scale_are_applied() {
        let mut s = Scenario::default();
        s.disturbance.amplitude = 1.5;
        s.disturbance.t_on = 3.0;
        let world = World::new(&s);
        let xs = [0.0, 0.5];
        let (mut before, mut after) = (Vec::new(), Vec::new());
        world.velocities(&xs, 2.9, &mut before);
        world.velocities(&xs, 3.0, &mut after);
        let f = Morse::new(s.plant.kernel.g, s.plant.kernel.l);
        assert!((before[0] - s.w() * f.f(-0.5)).abs() < 1e-15);
        assert!((after[0] - before[0] - 1.5).abs() < 1e-15);
        assert!(
            (before[0] + before[1]).abs() < 1e-15,
            "odd kernel: equal and opposite"
        );
    }
}
