//! A criterion [`Measurement`] of the benchmarking thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`), shared by the benches of every crate (included with `#[path]`).
//!
//! Why not criterion's default wall clock: this project's machines have two cores that other
//! builds and benchmarks share, and wall time then counts the time the bench thread waited for
//! a core (the same bench measured 2–4× apart at load averages of 6 and 16). The thread's CPU
//! time does not; what contention still costs (caches, a sibling hyper-thread) remains.
//! Reported values are nanoseconds, so criterion's `time:` and `thrpt:` lines read as usual.
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::Throughput;
use nix::time::{clock_gettime, ClockId};

/// CPU time of the calling thread, ns.
pub struct ThreadCpuTime;

fn now_ns() -> u64 {
    match clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID) {
        Ok(t) => t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64,
        // Linux always has this clock; a bench without it cannot measure anything
        Err(e) => panic!("clock_gettime(CLOCK_THREAD_CPUTIME_ID): {e}"),
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        now_ns()
    }
    fn end(&self, started: u64) -> u64 {
        now_ns().saturating_sub(started)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuNs
    }
}

/// Formats nanoseconds (ns … s) and throughputs per CPU second.
struct CpuNs;

/// The largest of the (factor, unit) steps whose threshold `typical` reaches.
fn pick(typical: f64, steps: &[(f64, f64, &'static str)]) -> (f64, &'static str) {
    let mut out = (steps[0].1, steps[0].2);
    for &(threshold, factor, unit) in steps {
        if typical >= threshold {
            out = (factor, unit);
        }
    }
    out
}

impl ValueFormatter for CpuNs {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        let (factor, unit) = pick(
            typical_ns,
            &[
                (0.0, 1.0, "ns"),
                (1e3, 1e-3, "µs"),
                (1e6, 1e-6, "ms"),
                (1e9, 1e-9, "s"),
            ],
        );
        values.iter_mut().for_each(|v| *v *= factor);
        unit
    }

    fn scale_throughputs(
        &self,
        typical_ns: f64,
        throughput: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        let (count, units): (f64, [&'static str; 4]) = match *throughput {
            Throughput::Elements(n) => (n as f64, ["elem/s", "Kelem/s", "Melem/s", "Gelem/s"]),
            Throughput::Bytes(n) | Throughput::BytesDecimal(n) => {
                (n as f64, ["B/s", "KB/s", "MB/s", "GB/s"])
            }
            Throughput::Bits(n) => (n as f64, ["b/s", "Kb/s", "Mb/s", "Gb/s"]),
        };
        let per_s = count * 1e9 / typical_ns;
        let (factor, unit) = pick(
            per_s,
            &[
                (0.0, 1.0, units[0]),
                (1e3, 1e-3, units[1]),
                (1e6, 1e-6, units[2]),
                (1e9, 1e-9, units[3]),
            ],
        );
        values
            .iter_mut()
            .for_each(|v| *v = count * 1e9 / *v * factor);
        unit
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}
