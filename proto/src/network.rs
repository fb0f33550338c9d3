//! Network effects as a reproducible input: every random draw of `network.jitter` and
//! `network.loss` is a pure function of (runtime.seed, observer, observed, tick, stream).
//!
//! A counter-based generator (no state carried from one draw to the next) is what makes a run
//! identical across engines and transports: an agent process and the in-process engine compute
//! the same draw for the same (observer, observed, tick) whatever order they visit them in.
//! The mixing is SplitMix64's finaliser (Steele, Lea & Flood 2014) applied to the key words in
//! turn, h ← mix(h ⊕ word): each `mix` is a bijection of u64 with full avalanche, so two keys
//! that differ in any bit give independent-looking outputs ([`ringswarm_model::draw`], shared
//! with the initial layouts).

pub use ringswarm_model::draw::{draw, uniform, Stream};

/// [`crate::msg::SectorEntry::flags`] bit set on the copy of an agent's entry that the
/// coordinator puts in the sector of the agent's *current* position when `network.delay` moved
/// its perceived position to another sector. The copy exists only so that its owner finds its
/// own world velocity among the sectors it reads; observers skip it (they see the entry in the
/// sector of the perceived position).
pub const OWNER_COPY: u32 = 4;

/// The draws of one run: its seed and the `network.*` probabilities and ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draws {
    pub seed: u64,
    /// P(entry lost), in [0, 1).
    pub loss: f64,
    /// Largest extra delay J, in ticks.
    pub jitter: u64,
}

impl Draws {
    /// Whether `observed`'s entry is missing from `observer`'s perception at `tick`:
    /// U < p with U uniform in [0, 1) (never for p = 0).
    #[inline]
    pub fn lost(&self, observer: u32, observed: u32, tick: u64) -> bool {
        self.loss > 0.0 && uniform(self.seed, observer, observed, tick, Stream::Loss) < self.loss
    }

    /// Extra delay of `observed` as `observer` perceives it at `tick`, uniform in 0..=J
    /// (Lemire's multiply-shift: ⌊h·(J+1)/2⁶⁴⌋, bias below 2⁻⁵⁴ for J ≤ 10⁴).
    #[inline]
    pub fn jitter(&self, observer: u32, observed: u32, tick: u64) -> u64 {
        if self.jitter == 0 {
            return 0;
        }
        let h = draw(self.seed, observer, observed, tick, Stream::Jitter) as u128;
        ((h * (self.jitter as u128 + 1)) >> 64) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: u64 = 200_000;

    #[test]
    fn a_draw_is_a_pure_function_of_its_key() {
        let a = draw(7, 1, 2, 3, Stream::Loss);
        assert_eq!(a, draw(7, 1, 2, 3, Stream::Loss));
        // every word of the key matters
        assert_ne!(a, draw(8, 1, 2, 3, Stream::Loss));
        assert_ne!(a, draw(7, 2, 1, 3, Stream::Loss));
        assert_ne!(a, draw(7, 1, 2, 4, Stream::Loss));
        assert_ne!(a, draw(7, 1, 2, 3, Stream::Jitter));
    }

    #[test]
    fn loss_happens_at_its_probability() {
        for p in [0.05, 0.3, 0.8] {
            let d = Draws {
                seed: 42,
                loss: p,
                jitter: 0,
            };
            let lost = (0..N).filter(|&k| d.lost(3, (k % 97) as u32, k)).count() as f64;
            // binomial: 5 standard deviations
            let sd = (N as f64 * p * (1.0 - p)).sqrt();
            assert!((lost - N as f64 * p).abs() < 5.0 * sd, "p = {p}: {lost}");
        }
        let none = Draws {
            seed: 42,
            loss: 0.0,
            jitter: 0,
        };
        assert!((0..1000).all(|k| !none.lost(0, 1, k)));
    }

    #[test]
    fn jitter_is_uniform_on_0_to_j() {
        let j = 4u64;
        let d = Draws {
            seed: 1,
            loss: 0.0,
            jitter: j,
        };
        let mut counts = [0u64; 5];
        for k in 0..N {
            let a = d.jitter(5, 6, k);
            assert!(a <= j);
            counts[a as usize] += 1;
        }
        // chi-square with 4 degrees of freedom: P(χ² > 18.5) ≈ 0.001
        let e = N as f64 / 5.0;
        let chi2: f64 = counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum();
        assert!(chi2 < 18.5, "{counts:?} chi2 = {chi2}");
        let zero = Draws { jitter: 0, ..d };
        assert!((0..1000).all(|k| zero.jitter(5, 6, k) == 0));
    }

    #[test]
    fn streams_and_neighbouring_keys_are_uncorrelated() {
        // Pearson correlation of the loss and jitter streams at one key, and of the loss
        // stream at consecutive ticks: |r| < 5/√N for independent uniforms
        let pairs = |f: &dyn Fn(u64) -> (f64, f64)| {
            let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for k in 0..N {
                let (x, y) = f(k);
                sx += x;
                sy += y;
                sxx += x * x;
                syy += y * y;
                sxy += x * y;
            }
            let n = N as f64;
            (sxy / n - sx * sy / n / n)
                / ((sxx / n - (sx / n).powi(2)) * (syy / n - (sy / n).powi(2))).sqrt()
        };
        let bound = 5.0 / (N as f64).sqrt();
        let r = pairs(&|k| {
            (
                uniform(9, 1, 2, k, Stream::Loss),
                uniform(9, 1, 2, k, Stream::Jitter),
            )
        });
        assert!(r.abs() < bound, "streams: r = {r}");
        let r = pairs(&|k| {
            (
                uniform(9, 1, 2, k, Stream::Loss),
                uniform(9, 1, 2, k + 1, Stream::Loss),
            )
        });
        assert!(r.abs() < bound, "ticks: r = {r}");
        let r = pairs(&|k| {
            (
                uniform(9, 1, 2, k, Stream::Loss),
                uniform(9, 2, 1, k, Stream::Loss),
            )
        });
        assert!(r.abs() < bound, "observer/observed swapped: r = {r}");
        let mean = (0..N)
            .map(|k| uniform(3, 0, 0, k, Stream::Loss))
            .sum::<f64>()
            / N as f64;
        assert!((mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / N as f64).sqrt());
    }
}
