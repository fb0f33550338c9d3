//! ringswarm-model: the mathematics of the swarm, and nothing else.
//!
//! No IPC, no files, no processes: every module here is a pure function of its inputs, so it
//! is tested alone and shared unchanged by the agent, the world, the in-process engine and
//! the paper-grid reference.
//!
//! - [`draw`]: counter-based random draws (network effects, initial layouts);
//! - [`layout`]: initial layouts (`swarm.initial`);
//! - [`metrics`]: L², W₁ on the circle, settling time, the peak after a switch-on;
//! - [`ring`]: the ring S = [−π, π), `wrap`, wrapped distances, evenly spaced layouts;
//! - [`kernel`]: the interaction kernel f (repulsive Morse);
//! - [`kde`]: the von Mises kernel K and density estimates ρ(x) = w Σ_j K(x − x_j);
//! - [`grid`]: the M-point grid and circular convolutions (rustfft);
//! - [`sectors`]: the ring cut into S sectors no narrower than r_s (sensing by sectors);
//! - [`ring_sum`]: the world's interaction sum w Σ_{j≠i} f(d_ij) in O(N log N).
pub mod draw;
pub mod grid;
pub mod kde;
pub mod kernel;
pub mod layout;
pub mod metrics;
pub mod ring;
pub mod ring_sum;
pub mod sectors;
