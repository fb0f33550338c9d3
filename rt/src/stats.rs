//! Durations recorded inside a run (where a tick's time goes) and their percentiles: one
//! histogram type for every process, so agents, the coordinator and the benches summarise the
//! same way. Recording allocates nothing (the buckets are sized at creation).
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Longest duration recorded exactly; longer ones are clamped to it (a stopped process).
const MAX_NS: u64 = 100_000_000_000;

/// A histogram of durations in ns (2 significant digits, 1 ns … 100 s: ~30 kB).
#[derive(Debug, Clone)]
pub struct DurationHist(Option<hdrhistogram::Histogram<u64>>);

impl Default for DurationHist {
    fn default() -> Self {
        Self::new()
    }
}

impl DurationHist {
    pub fn new() -> Self {
        Self::with_digits(2)
    }

    /// With `digits` significant digits (1–5; 3 for a run's tick times: ~0.1 %, ~450 kB).
    pub fn with_digits(digits: u8) -> Self {
        // the bounds are constants within hdrhistogram's limits, so this is `Some`; a `None`
        // would only make the histogram record nothing, never panic
        Self(hdrhistogram::Histogram::new_with_bounds(1, MAX_NS, digits.clamp(1, 5)).ok())
    }

    /// Records a duration given in ms (a non-finite or negative one as 1 ns).
    pub fn record_ms(&mut self, ms: f64) {
        self.record_ns(if ms.is_finite() && ms > 0.0 {
            (ms * 1e6) as u64
        } else {
            1
        });
    }

    /// Records a duration given in µs (a non-finite or negative one as 1 ns).
    pub fn record_us(&mut self, us: f64) {
        self.record_ns(if us.is_finite() && us > 0.0 {
            (us * 1e3) as u64
        } else {
            1
        });
    }

    /// Records `ns` (clamped to 1 ns … 100 s).
    pub fn record_ns(&mut self, ns: u64) {
        if let Some(h) = &mut self.0 {
            h.saturating_record(ns.clamp(1, MAX_NS));
        }
    }

    pub fn record(&mut self, d: Duration) {
        self.record_ns(u64::try_from(d.as_nanos()).unwrap_or(MAX_NS));
    }

    pub fn len(&self) -> u64 {
        self.0.as_ref().map_or(0, |h| h.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The value at quantile `q` (in [0, 1]; 0.999 for p99.9) in µs; 0 when empty.
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.0
            .as_ref()
            .filter(|h| !h.is_empty())
            .map_or(0.0, |h| h.value_at_quantile(q.clamp(0.0, 1.0)) as f64 / 1e3)
    }

    /// p50, p99 and max in µs.
    pub fn summary(&self) -> Summary {
        let Some(h) = self.0.as_ref().filter(|h| !h.is_empty()) else {
            return Summary::default();
        };
        let us = |ns: u64| ns as f64 / 1e3;
        Summary {
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            max_us: us(h.max()),
            count: h.len(),
        }
    }
}

/// Percentiles of one recorded duration, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Summary {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub count: u64,
}

/// CPU time (user + system) this process has used so far.
pub fn process_cpu() -> Duration {
    use nix::sys::resource::{getrusage, UsageWho};
    getrusage(UsageWho::RUSAGE_SELF)
        .map(|u| {
            let tv = |t: nix::sys::time::TimeVal| {
                Duration::from_secs(t.tv_sec().max(0) as u64)
                    + Duration::from_micros(t.tv_usec().max(0) as u64)
            };
            tv(u.user_time()) + tv(u.system_time())
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_durations() {
        let mut h = DurationHist::new();
        for us in 1..=100u64 {
            h.record(Duration::from_micros(us));
        }
        let s = h.summary();
        assert_eq!(s.count, 100);
        // 2 significant digits
        assert!((s.p50_us - 50.0).abs() <= 0.5, "{s:?}");
        assert!((s.p99_us - 99.0).abs() <= 1.0, "{s:?}");
        assert!((s.max_us - 100.0).abs() <= 1.0, "{s:?}");
        assert!((h.quantile_us(0.999) - 100.0).abs() <= 1.0, "{s:?}");
        assert!(h.quantile_us(0.5) <= h.quantile_us(0.999));
        h.record_ns(u64::MAX);
        assert!(h.summary().max_us >= 99e6);
        assert_eq!(DurationHist::new().summary(), Summary::default());
        assert_eq!(DurationHist::new().quantile_us(0.999), 0.0);
    }

    #[test]
    fn cpu_time_moves() {
        let a = process_cpu();
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        assert!(process_cpu() > a);
    }
}
