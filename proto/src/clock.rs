//! The free-running clock (DESIGN §7): a fixed-rate pacer shared by the world's loop and every
//! agent's loop, so both keep the same schedule semantics.
use std::time::{Duration, Instant};

/// Sleeps until the next period of a fixed rate. A period that is already late restarts the
/// schedule from now: a slow step delays what follows instead of causing a catch-up burst.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pacer {
    period: Duration,
    next: Instant,
}

impl Pacer {
    /// A pacer at `rate_hz` (> 0) whose schedule starts now.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period: Duration::from_secs_f64(1.0 / rate_hz),
            next: Instant::now(),
        }
    }

    /// Restarts the schedule from now.
    pub fn restart(&mut self) {
        self.next = Instant::now();
    }

    /// Blocks (sleeps, never spins) until the next period.
    pub fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        } else {
            self.next = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paces_at_the_rate_without_bursting() {
        let mut p = Pacer::new(200.0);
        let t0 = Instant::now();
        for _ in 0..10 {
            p.wait();
        }
        let dt = t0.elapsed();
        assert!(dt >= Duration::from_millis(50), "{dt:?}");
        // after a late period the next wait sleeps a full period again
        std::thread::sleep(Duration::from_millis(30));
        p.wait();
        let t1 = Instant::now();
        p.wait();
        assert!(t1.elapsed() >= Duration::from_millis(4));
    }
}
