//! The plant: the agent's body under nature's forward Euler step (ARCHITECTURE.md, "The model",
//! "Timing"). The paper's kinematic plant is x(k+1) = wrap(x(k) + dt·(v_world + u_i)); the robot
//! keys of `[plant]` ([`Body`]) add, each off by default:
//! - saturation: u_i clamped to [−v_max, v_max] (the world velocity is nature's, never clamped);
//! - a second-order lag v̇_i = (u_i − v_i)/τ, integrated exactly over a step,
//!   v(k+1) = u + (v(k) − u)·e^{−dt/τ}, then x(k+1) = x(k) + dt·(v_world + v(k+1)): as τ → 0,
//!   e^{−dt/τ} → 0 and the step is the kinematic one;
//! - actuation noise (Euler–Maruyama): x(k+1) += σ_a √dt ξ, ξ ~ N(0, 1) drawn from
//!   (runtime.seed, agent, tick), so every engine and transport draws the same.
use ringswarm_model::draw::{normal, Stream};
use ringswarm_model::ring::wrap;
use ringswarm_proto::config::PlantConfig;

/// The paper's kinematic step.
#[inline]
pub fn step(x: f64, v_world: f64, u: f64, dt: f64) -> f64 {
    wrap(x + dt * (v_world + u))
}

/// One agent's body: its plant keys and, for a second-order plant, its velocity.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    id: u32,
    seed: u64,
    v_max: Option<f64>,
    /// e^{−dt/τ} of a second-order plant.
    lag: Option<f64>,
    /// σ_a √dt.
    noise: f64,
    v: f64,
    /// What the body was asked and did, so far.
    actuation: Actuation,
    /// The last step's motion.
    last: Motion,
}

/// What a body was commanded over its steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Actuation {
    /// Steps taken.
    pub steps: u64,
    /// Steps whose command |u_i| exceeded v_max (and was clamped).
    pub saturated: u64,
    /// The largest |u_i| the law demanded, before saturation.
    pub max_command: f64,
}

impl Actuation {
    /// The actuation of two bodies (or two stretches of one) together.
    pub fn merge(self, o: Actuation) -> Actuation {
        Actuation {
            steps: self.steps + o.steps,
            saturated: self.saturated + o.saturated,
            max_command: self.max_command.max(o.max_command),
        }
    }

    /// The fraction of steps whose command was saturated (0 with no steps).
    pub fn saturated_fraction(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.saturated as f64 / self.steps as f64
        }
    }
}

/// One step's motion: x(k+1) = wrap(x(k) + dt·(v_world + velocity) + noise).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Motion {
    /// The world velocity (nature's, never clamped).
    pub v_world: f64,
    /// The law's command u_i, before saturation.
    pub demanded: f64,
    /// The command after saturation.
    pub applied: f64,
    /// The velocity the body moved with (`applied` for a kinematic plant, the lagged v_i for
    /// a second-order one).
    pub velocity: f64,
}

impl Body {
    pub fn new(c: &PlantConfig, id: u32, seed: u64, dt: f64) -> Self {
        Self {
            id,
            seed,
            v_max: c.v_max,
            lag: c.tau.map(|tau| (-dt / tau).exp()),
            noise: c.actuation_noise * dt.sqrt(),
            v: 0.0,
            actuation: Actuation::default(),
            last: Motion::default(),
        }
    }

    /// x(k+1) from x(k) = `x` at `tick` under `v_world` and the command `u`.
    #[inline]
    pub fn step(&mut self, x: f64, v_world: f64, u: f64, dt: f64, tick: u64) -> f64 {
        let demanded = u;
        self.actuation.steps += 1;
        if u.abs() > self.actuation.max_command {
            self.actuation.max_command = u.abs();
        }
        let u = match self.v_max {
            Some(m) if u.abs() > m => {
                self.actuation.saturated += 1;
                u.clamp(-m, m)
            }
            _ => u,
        };
        let v = match self.lag {
            Some(a) => {
                self.v = u + (self.v - u) * a;
                self.v
            }
            None => u,
        };
        self.last = Motion {
            v_world,
            demanded,
            applied: u,
            velocity: v,
        };
        let mut next = x + dt * (v_world + v);
        if self.noise > 0.0 {
            next += self.noise * normal(self.seed, self.id, 0, tick, Stream::Actuation);
        }
        wrap(next)
    }

    /// The velocity the body moves with (second order), or the last command's.
    pub fn velocity(&self) -> f64 {
        self.v
    }

    /// Ticks whose command exceeded v_max.
    pub fn saturated(&self) -> u64 {
        self.actuation.saturated
    }

    /// What the body was commanded so far.
    pub fn actuation(&self) -> Actuation {
        self.actuation
    }

    /// The last step's motion.
    pub fn last_motion(&self) -> Motion {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(v_max: Option<f64>, tau: Option<f64>, noise: f64) -> PlantConfig {
        PlantConfig {
            v_max,
            tau,
            actuation_noise: noise,
        }
    }

    #[test]
    fn the_default_body_is_the_kinematic_step_bit_for_bit() {
        let mut b = Body::new(&cfg(None, None, 0.0), 3, 1, 1e-3);
        for (x, vw, u) in [(0.1, 0.2, -3.0), (3.1, 5.0, 7.0), (-3.0, -1.0, 0.5)] {
            assert_eq!(
                b.step(x, vw, u, 1e-3, 9).to_bits(),
                step(x, vw, u, 1e-3).to_bits()
            );
        }
    }

    #[test]
    fn saturation_clamps_the_command_not_the_world() {
        let mut b = Body::new(&cfg(Some(1.0), None, 0.0), 0, 0, 0.01);
        let x = b.step(0.0, 5.0, -30.0, 0.01, 0);
        assert!((x - 0.01 * (5.0 - 1.0)).abs() < 1e-15, "{x}");
        assert_eq!(b.saturated(), 1);
        assert_eq!(
            b.last_motion(),
            Motion {
                v_world: 5.0,
                demanded: -30.0,
                applied: -1.0,
                velocity: -1.0
            }
        );
        b.step(0.0, 0.0, 0.5, 0.01, 1);
        assert_eq!(b.saturated(), 1);
        let a = b.actuation();
        assert_eq!((a.steps, a.saturated, a.max_command), (2, 1, 30.0));
        assert_eq!(a.saturated_fraction(), 0.5);
    }

    #[test]
    fn the_lag_relaxes_to_the_command_and_vanishes_as_tau_goes_to_zero() {
        let dt = 1e-3;
        let mut b = Body::new(&cfg(None, Some(0.1), 0.0), 0, 0, dt);
        for k in 0..1000 {
            b.step(0.0, 0.0, 2.0, dt, k);
        }
        // one time unit = 10 τ: v = 2(1 − e^{−10})
        assert!((b.velocity() - 2.0 * (1.0 - (-10.0f64).exp())).abs() < 1e-12);
        let mut fast = Body::new(&cfg(None, Some(1e-9), 0.0), 0, 0, dt);
        let x = fast.step(0.3, 0.1, 2.0, dt, 0);
        assert_eq!(x.to_bits(), step(0.3, 0.1, 2.0, dt).to_bits());
    }

    #[test]
    fn noise_is_the_seeds_and_has_variance_sigma2_dt() {
        let dt = 1e-2;
        let draw = |seed: u64| {
            let mut b = Body::new(&cfg(None, None, 0.5), 7, seed, dt);
            (0..20_000u64).map(move |k| b.step(0.0, 0.0, 0.0, dt, k))
        };
        let a: Vec<f64> = draw(1).collect();
        assert_eq!(a, draw(1).collect::<Vec<_>>());
        assert_ne!(a, draw(2).collect::<Vec<_>>());
        let var = a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64;
        assert!((var / (0.25 * dt) - 1.0).abs() < 0.05, "{var}");
    }
}
