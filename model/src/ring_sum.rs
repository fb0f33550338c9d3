//! The exact O(N log N) sum of one exponential scale of the Morse kernel over the ring.
//!
//! For a length scale ℓ and agents at x_i ∈ [−π, π), with d_ij = wrap(x_i − x_j) ∈ [−π, π):
//!
//!   S_i(ℓ) = Σ_{j≠i} sign(d_ij) e^{−|d_ij|/ℓ}   (pairs with d_ij ∈ {0, −π} contribute 0),
//!
//! so that the world's Σ_j f(d_ij) = S_i(1) − G·S_i(L). Split by side: B_i sums over the agents
//! *behind* i (d_ij ∈ (0, π)), A_i over those *ahead* (d_ij ∈ (−π, 0)), S_i = B_i − A_i.
//!
//! Sort the positions, y_0 ≤ … ≤ y_{n−1} (ties broken by index: a total order, so the same
//! input gives the same permutation and the same bits), and unroll the ring once:
//! z_k = y_k, z_{k+n} = y_k + 2π (the wrap). On the unrolled line every arc of length π is a
//! contiguous window, found by a pointer that only moves one way, and both sides satisfy a
//! recurrence whose factors are all ≤ 1 (nothing can overflow, whatever ℓ > 0):
//!
//!   A_k = e^{−(z_{k+1} − z_k)/ℓ} (c_{k+1} + A_{k+1}) − Σ_{m leaving the window} e^{−(z_m − z_k)/ℓ}
//!
//! (descending k; c_{k+1} the number of agents at exactly z_{k+1}, so coincident agents never
//! see each other), the leaving terms being those with z_m − z_k ≥ π, each subtracted once
//! (so each is ≤ e^{−π/ℓ}: no catastrophic cancellation); B is the mirror image, ascending.
//! A gap ≥ π empties the window (the sum restarts at 0). Cost: O(n) exponentials per scale
//! after the sort; the sort reuses the previous permutation (adaptive on nearly sorted input).
//!
//! The step factor e^{−(z_{k+1} − z_k)/ℓ} of both recurrences depends only on k mod n: the
//! unrolled gaps repeat bit for bit (z_{k+n+1} − z_{k+n} is computed from the same two sorted
//! positions as z_{k+1} − z_k), so the n of them are evaluated once per scale and shared by
//! both sides (n exponentials instead of 4n − 2; the same bits as evaluating each in place).
//! Both scales of the kernel run in the same pass (their control flow is the gaps').
use std::f64::consts::PI;

const TAU: f64 = 2.0 * PI;

/// Reusable buffers: the sorted permutation (kept between calls: positions change little
/// between ticks, so re-sorting it is close to linear) and the sorted positions.
#[derive(Debug, Clone, Default)]
pub struct RingSum {
    order: Vec<u32>,
    y: Vec<f64>,
    ahead: Vec<f64>,
    behind: Vec<f64>,
    /// z_{p+1} − z_p (p < n) and e^{−(z_{p+1} − z_p)/ℓ_s} at p·K + s (only where 0 < gap < π);
    /// `ahead` and `behind` likewise hold K sums per agent.
    gaps: Vec<f64>,
    steps: Vec<f64>,
}

impl RingSum {
    /// Sorts `xs` (by position, ties by index) into the internal order.
    pub fn sort(&mut self, xs: &[f64]) {
        let n = xs.len();
        if self.order.len() != n {
            self.order.clear();
            self.order.extend(0..n as u32);
        }
        // a total order: the permutation does not depend on the one it starts from
        self.order
            .sort_by(|&a, &b| xs[a as usize].total_cmp(&xs[b as usize]).then(a.cmp(&b)));
        self.y.clear();
        self.y.extend(self.order.iter().map(|&i| xs[i as usize]));
    }

    /// z_m − z_k for k ≤ m < 2n, computed from the differences of the sorted positions (the
    /// 2π of the wrap added last, so close agents keep their exact gap).
    #[inline]
    fn gap(&self, k: usize, m: usize) -> f64 {
        let n = self.y.len();
        let (wk, wm) = (k >= n, m >= n);
        let d = self.y[if wm { m - n } else { m }] - self.y[if wk { k - n } else { k }];
        if wm && !wk {
            d + TAU
        } else {
            d
        }
    }

    /// Adds Σ_s `coef_s`·S_i(ℓ_s) to `out[i]` for every agent (in the order of the `xs` given
    /// to the last [`RingSum::sort`]), for the K `(ℓ_s, coef_s)` of `scales`.
    ///
    /// The recurrences' control flow (runs, resets, the window pointers) depends only on the
    /// gaps, so the K scales share one pass; each scale's arithmetic is the one it has alone,
    /// and `out[i]` receives the scales in their given order (the same bits as K passes).
    pub fn add_scales<const K: usize>(&mut self, scales: [(f64, f64); K], out: &mut [f64]) {
        let n = self.y.len();
        if n < 2 {
            return;
        }
        let inv = scales.map(|(ell, _)| 1.0 / ell);
        let mut ahead = std::mem::take(&mut self.ahead);
        let mut behind = std::mem::take(&mut self.behind);
        let mut gaps = std::mem::take(&mut self.gaps);
        let mut steps = std::mem::take(&mut self.steps);
        ahead.clear();
        ahead.resize(n * K, 0.0);
        behind.clear();
        behind.resize(n * K, 0.0);
        gaps.clear();
        steps.clear();
        for p in 0..n {
            let g = self.gap(p, p + 1);
            gaps.push(g);
            for iv in inv {
                steps.push(if g > 0.0 && g < PI {
                    (-g * iv).exp()
                } else {
                    0.0
                });
            }
        }

        // ahead: A_k over z_m ∈ (z_k, z_k + π), descending k over the unrolled ring
        let mut a = [0.0; K];
        let mut run = 1.0; // agents at exactly z_{k+1}
        let mut hi = 2 * n; // first index with z_m ≥ z_k + π
        for k in (0..2 * n - 1).rev() {
            let p = if k >= n { k - n } else { k };
            let g = gaps[p];
            if g == 0.0 {
                run += 1.0;
            } else if g >= PI {
                a = [0.0; K];
                run = 1.0;
                hi = k + 1;
            } else {
                for (s, a) in a.iter_mut().enumerate() {
                    *a = steps[p * K + s] * (run + *a);
                }
                run = 1.0;
                while hi > k + 1 {
                    let d = self.gap(k, hi - 1);
                    if d < PI {
                        break;
                    }
                    hi -= 1;
                    for (a, iv) in a.iter_mut().zip(inv) {
                        *a -= (-d * iv).exp();
                    }
                }
            }
            if k < n {
                ahead[k * K..(k + 1) * K].copy_from_slice(&a);
            }
        }

        // behind: B_k over z_m ∈ (z_k − π, z_k), ascending k over the unrolled ring
        let mut b = [0.0; K];
        let mut run = 1.0; // agents at exactly z_{k−1}
        let mut lo = 0; // first index with z_m > z_k − π
        for k in 1..2 * n {
            let p = if k > n { k - 1 - n } else { k - 1 };
            let g = gaps[p];
            if g == 0.0 {
                run += 1.0;
            } else if g >= PI {
                b = [0.0; K];
                run = 1.0;
                lo = k;
            } else {
                for (s, b) in b.iter_mut().enumerate() {
                    *b = steps[p * K + s] * (run + *b);
                }
                run = 1.0;
                while lo < k {
                    let d = self.gap(lo, k);
                    if d < PI {
                        break;
                    }
                    for (b, iv) in b.iter_mut().zip(inv) {
                        *b -= (-d * iv).exp();
                    }
                    lo += 1;
                }
            }
            if k >= n {
                behind[(k - n) * K..(k - n + 1) * K].copy_from_slice(&b);
            }
        }

        for p in 0..n {
            let o = &mut out[self.order[p] as usize];
            for (s, &(_, coef)) in scales.iter().enumerate() {
                *o += coef * (behind[p * K + s] - ahead[p * K + s]);
            }
        }
        self.ahead = ahead;
        self.behind = behind;
        self.gaps = gaps;
        self.steps = steps;
    }
}
