//! Counter-based random draws: every draw is a pure function of its key (seed, two ids, a
//! counter, a stream), with no state carried from one draw to the next. This is what makes a
//! run identical across engines, transports and hosts: an agent process and the in-process
//! engine compute the same draw for the same key whatever order they visit keys in.
//!
//! The mixing is SplitMix64's finaliser (Steele, Lea & Flood 2014) applied to the key words in
//! turn, h ← mix(h ⊕ word): each `mix` is a bijection of u64 with full avalanche, so two keys
//! that differ in any bit give independent-looking outputs.

/// What a draw is for: the streams of one key are independent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    Loss = 1,
    Jitter = 2,
    /// An initial layout (`swarm.initial`): key (agent, attempt).
    Layout = 3,
    /// Actuation noise (`plant.actuation_noise`): key (agent, 0, tick).
    Actuation = 4,
    /// Sensing noise (`plant.sensing_noise`): key (observer, observed, tick).
    Sensing = 5,
}

const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function: z ← (z ⊕ z≫30)·c₁, z ← (z ⊕ z≫27)·c₂, z ⊕ z≫31, after adding
/// the golden-ratio increment.
#[inline]
fn mix(z: u64) -> u64 {
    let mut z = z.wrapping_add(GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The raw 64-bit draw for one key.
#[inline]
pub fn draw(seed: u64, observer: u32, observed: u32, tick: u64, stream: Stream) -> u64 {
    let ids = ((observer as u64) << 32) | observed as u64;
    mix(mix(mix(mix(seed) ^ ids) ^ tick) ^ stream as u64)
}

/// The draw as a uniform f64 in [0, 1) (the top 53 bits).
#[inline]
pub fn uniform(seed: u64, observer: u32, observed: u32, tick: u64, stream: Stream) -> f64 {
    (draw(seed, observer, observed, tick, stream) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw for one key, by Box–Muller from two uniforms (the second under the
/// counter with its top bit set; counters never reach 2⁶³).
#[inline]
pub fn normal(seed: u64, observer: u32, observed: u32, tick: u64, stream: Stream) -> f64 {
    let u1 = uniform(seed, observer, observed, tick, stream);
    let u2 = uniform(seed, observer, observed, tick | (1 << 63), stream);
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_have_mean_0_and_variance_1() {
        let n = 100_000u64;
        let xs: Vec<f64> = (0..n)
            .map(|k| normal(3, 1, 2, k, Stream::Actuation))
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!(mean.abs() < 5.0 / (n as f64).sqrt(), "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        assert!(xs.iter().all(|x| x.is_finite()));
    }
}
