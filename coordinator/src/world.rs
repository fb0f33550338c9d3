//! The world: what nature does to each agent (DESIGN §1, §3).
//!
//! v_i^world = w Σ_{j≠i} f(d_ij) + d(x_i, t), the exact pairwise sum in a canonical order (the
//! order of the `positions` slice, which callers keep sorted by agent id), so every engine gets
//! the same bits.
use ringswarm_proto::kernel::Morse;
use ringswarm_proto::ring::TAU;
use ringswarm_proto::scenario::Scenario;
use std::f64::consts::PI;

#[derive(Debug, Clone)]
pub struct World {
    f: Morse,
    w: f64,
    d_hat: f64,
    t_on: f64,
}

impl World {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            f: Morse::new(scenario.plant.kernel.g, scenario.plant.kernel.l),
            w: scenario.w(),
            d_hat: scenario.disturbance.amplitude,
            t_on: scenario.disturbance.t_on,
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

    /// World velocities for agents at `positions` (canonical order) at time t, into `out`.
    ///
    /// Uses f(d_ji) = −f(d_ij) (N(N−1)/2 pairs) and e^{−|d_ij|} = e^{∓x_i}e^{±x_j}(e^{−2π} when
    /// the pair wraps): 4N exponentials per tick instead of N(N−1), same value to a few ulp.
    /// The same factorisation of e^{−|d|/L} needs e^{π/L} to be finite with room to spare:
    /// for L < π/300 (sharp attraction) that term is computed per pair instead.
    pub fn velocities(&self, positions: &[f64], t: f64, out: &mut Vec<f64>) {
        let n = positions.len();
        out.clear();
        out.resize(n, 0.0);
        let inv_l = 1.0 / self.f.l;
        let factor_l = PI * inv_l <= 300.0;
        let g = self.f.g;
        let ex: Vec<[f64; 4]> = positions
            .iter()
            .map(|&x| {
                let (a, b) = if factor_l {
                    ((x * inv_l).exp(), (-x * inv_l).exp())
                } else {
                    (0.0, 0.0)
                };
                [x.exp(), (-x).exp(), a, b]
            })
            .collect();
        let wrap1 = (-TAU).exp();
        let wrap_l = if factor_l { (-TAU * inv_l).exp() } else { 0.0 };
        for i in 0..n {
            let xi = positions[i];
            let ei = ex[i];
            let mut acc = 0.0;
            for j in (i + 1)..n {
                let raw = xi - positions[j];
                let ej = ex[j];
                // (sign of d_ij, e^{−|d|}, e^{−|d|/L})
                let (sign, e1, mut el) = if raw > PI {
                    (-1.0, ei[0] * ej[1] * wrap1, ei[2] * ej[3] * wrap_l)
                } else if raw < -PI {
                    (1.0, ei[1] * ej[0] * wrap1, ei[3] * ej[2] * wrap_l)
                } else if raw == -PI || raw == PI || raw == 0.0 {
                    continue;
                } else if raw > 0.0 {
                    (1.0, ei[1] * ej[0], ei[3] * ej[2])
                } else {
                    (-1.0, ei[0] * ej[1], ei[2] * ej[3])
                };
                if !factor_l {
                    let d = if raw > PI {
                        raw - TAU
                    } else if raw < -PI {
                        raw + TAU
                    } else {
                        raw
                    };
                    el = (-d.abs() * inv_l).exp();
                }
                let fij = sign * (e1 - g * el);
                acc += fij;
                out[j] -= fij;
            }
            out[i] += acc;
        }
        for (v, &x) in out.iter_mut().zip(positions) {
            *v = self.w * *v + self.disturbance(x, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocities_equal_naive_sum() {
        let s = Scenario::default();
        let world = World::new(&s);
        let xs: Vec<f64> = (0..37)
            .map(|i| ((i * 7919) % 100) as f64 * 0.0628 - 3.1)
            .collect();
        let mut v = Vec::new();
        world.velocities(&xs, 0.0, &mut v);
        let f = Morse::new(0.5, 0.5);
        for (i, &xi) in xs.iter().enumerate() {
            let naive: f64 = xs
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, &xj)| f.f(xi - xj))
                .sum();
            assert!((naive - v[i]).abs() < 1e-12, "{i}: {naive} vs {}", v[i]);
        }
    }

    #[test]
    fn sharp_attraction_stays_finite() {
        // L = 0.005: e^{π/L} = e^{628} overflows; the per-pair form must agree with f
        for l in [0.005, 0.01, 0.0105] {
            let mut s = Scenario::default();
            s.plant.kernel.l = l;
            let world = World::new(&s);
            let xs: Vec<f64> = (0..23).map(|i| -3.1 + i as f64 * 0.27).collect();
            let mut v = Vec::new();
            world.velocities(&xs, 0.0, &mut v);
            let f = Morse::new(0.5, l);
            for (i, &xi) in xs.iter().enumerate() {
                let naive: f64 = xs
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, &xj)| f.f(xi - xj))
                    .sum();
                assert!(v[i].is_finite(), "L = {l}, agent {i}: {}", v[i]);
                assert!(
                    (naive - v[i]).abs() < 1e-12,
                    "L = {l}, {i}: {naive} vs {}",
                    v[i]
                );
            }
        }
    }
}
