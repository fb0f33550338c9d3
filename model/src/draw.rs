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
