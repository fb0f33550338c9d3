//! The plant: nature's forward Euler step (ARCHITECTURE.md: model, timing),
//! x(k+1) = wrap(x(k) + dt·(v_world + u_i)).
use ringswarm_model::ring::wrap;

#[inline]
pub fn step(x: f64, v_world: f64, u: f64, dt: f64) -> f64 {
    wrap(x + dt * (v_world + u))
}
