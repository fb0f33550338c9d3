//! The free-running clock (ARCHITECTURE.md, "Timing"): a fixed-rate pacer shared by the world's loop and every
//! agent's loop, so both keep the same schedule semantics.
use std::time::{Duration, Instant};

/// Sleeps until the next period of a fixed rate. A period that is already late restarts the
/// schedule from now: a slow step delays what follows instead of causing a catch-up burst.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pacer {
    period: Duration,
    next: Instant,
    late: u64,
}

impl Pacer {
    /// A pacer at `rate_hz` (> 0) whose schedule starts now.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period: Duration::from_secs_f64(1.0 / rate_hz),
            next: Instant::now(),
            late: 0,
        }
    }

    /// Restarts the schedule from now.
    pub fn restart(&mut self) {
        self.next = Instant::now();
    }

    /// Blocks (sleeps, never spins) until the next period. A period that is already over
    /// when `wait` is called is not made up for (no burst of catch-up periods): the schedule
    /// restarts from now and the period counts as [`Pacer::late`].
    pub fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        } else {
            self.next = now;
            self.late += 1;
        }
    }

    /// Periods whose deadline had passed before [`Pacer::wait`] was called: the loop could not
    /// keep its rate then.
    pub fn late(&self) -> u64 {
        self.late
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
        // after a late period the next wait sleeps a full period again (a loaded machine may
        // already have made some of the ten late: count from here)
        let before = p.late();
        assert!(before <= 10);
        std::thread::sleep(Duration::from_millis(30));
        p.wait();
        assert_eq!(
            p.late(),
            before + 1,
            "a wait called past its deadline is one late period"
        );
        let t1 = Instant::now();
        p.wait();
        assert!(t1.elapsed() >= Duration::from_millis(4));
    }
}

/// Parses a command-line duration in seconds: finite, in [0, 10⁶] (a negative, NaN or infinite
/// value would panic in `Duration::from_secs_f64`). For clap's `value_parser`.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if v.is_finite() && (0.0..=1e6).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s}: allowed [0, 1e6] seconds"))
    }
}

/// Parses a rate in Hz: finite, in (0, 10⁵] (the range of `runtime.rate_hz`).
pub fn parse_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a rate in Hz"))?;
    if v.is_finite() && v > 0.0 && v <= 1e5 {
        Ok(v)
    } else {
        Err(format!("{s}: allowed (0, 1e5] Hz"))
    }
}

/// Parses a deadline in ms: finite, in [1, 60000] (the range of `runtime.deadline_ms`).
pub fn parse_deadline_ms(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number of ms"))?;
    if v.is_finite() && (1.0..=60_000.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s}: allowed [1, 60000] ms"))
    }
}

/// The longest a healthy remote bridge stays silent (several hosts): it sends an empty batch
/// up when it has sent nothing for this long.
pub const HOST_BEAT: Duration = Duration::from_millis(250);

/// Allowed `--host-timeout`s, seconds: at least 4 [`HOST_BEAT`]s, and below Zenoh's 10 s
/// lease, so the hub's own silence timer (not a closed session) decides what a partition is.
pub const HOST_TIMEOUT_S: std::ops::RangeInclusive<f64> = 1.0..=9.0;

/// The default `--host-timeout`, seconds.
pub const DEFAULT_HOST_TIMEOUT_S: f64 = 3.0;

/// `--host-timeout SECONDS` (the launcher's `run` and the hub bridge alike): how long a hub
/// hears nothing from its remote host before it gives the host up, checked against
/// [`HOST_TIMEOUT_S`]. A partition shorter than this only makes the host's agents stragglers.
pub fn parse_host_timeout(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("--host-timeout {text:?}: expected seconds, e.g. 3"))?;
    if !HOST_TIMEOUT_S.contains(&v) {
        return Err(format!(
            "--host-timeout {v}: must be in [{}, {}] s (at least 4 heartbeats of {} ms, below \
             Zenoh's 10 s lease)",
            HOST_TIMEOUT_S.start(),
            HOST_TIMEOUT_S.end(),
            HOST_BEAT.as_millis()
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod parse_tests {
    use super::*;

    #[test]
    fn durations_and_rates_on_the_command_line() {
        assert_eq!(parse_seconds("2.5"), Ok(2.5));
        for bad in ["-1", "nan", "inf", "1e7", "x", ""] {
            assert!(parse_seconds(bad).is_err(), "{bad}");
        }
        assert!(
            parse_rate("0").is_err() && parse_rate("-5").is_err() && parse_rate("NaN").is_err()
        );
        assert_eq!(parse_rate("200"), Ok(200.0));
        assert!(parse_deadline_ms("0.5").is_err() && parse_deadline_ms("inf").is_err());
    }

    #[test]
    fn the_host_timeout_is_range_checked() {
        assert_eq!(parse_host_timeout("3"), Ok(3.0));
        assert_eq!(parse_host_timeout("9"), Ok(9.0));
        for bad in ["0.5", "0.9", "9.5", "10", "nan", "-1", "x", "inf"] {
            let e = parse_host_timeout(bad).expect_err(bad);
            assert!(e.starts_with("--host-timeout"), "{e}");
        }
    }
}
