//! Scheduling of a run's own processes: agents below the world, the world optionally real-time.
//!
//! On a machine with fewer cores than agents, every runnable agent takes an equal share of the
//! CPU, and the world's timer loop (free mode) is one more process among N + 1: with 100
//! agents at 1000 Hz on 2 cores it ran at ≈ 40 Hz (BENCHMARKS.md, "Free mode: the world's clock"). The world is the
//! plant, and a real plant never lags its controllers, so the simulated one takes precedence:
//! agents raise their own niceness by `runtime.agent_nice` (allowed to any user), and the
//! coordinator may ask for `SCHED_FIFO` (`runtime.world_sched = "fifo"`, root or
//! `CAP_SYS_NICE`).
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// Why the scheduling of this process could not be changed.
#[derive(Debug, thiserror::Error)]
pub enum SchedError {
    #[error("setpriority(nice {nice}) refused: {source}")]
    Nice { nice: i32, source: std::io::Error },
    #[error("SCHED_FIFO at priority {priority} refused: {reason} (needs root or CAP_SYS_NICE)")]
    Fifo { priority: u8, reason: String },
}

/// The real-time priority the world asks for: low among real-time tasks (1..=99), so the
/// kernel's own real-time threads still come first.
pub const WORLD_FIFO_PRIORITY: u8 = 10;

/// Sets the calling thread's niceness to `nice` (0..=19: raising it is always permitted). On
/// Linux the niceness is per thread: call it first thing in `main`, and every thread created
/// afterwards inherits it.
pub(crate) fn nice_self(nice: i32) -> Result<(), SchedError> {
    rustix::process::setpriority_process(None, nice).map_err(|e| SchedError::Nice {
        nice,
        source: e.into(),
    })
}

/// Raises the calling thread's niceness by `by` (≥ 0) from what it inherited, to at most 19;
/// returns the niceness it now has. Relative, so agents stay below a launcher that itself runs
/// niced (an absolute value would put them above it).
pub fn raise_nice(by: i32) -> Result<i32, SchedError> {
    let from = own_nice().unwrap_or(0);
    let nice = from.saturating_add(by.max(0)).min(19);
    nice_self(nice)?;
    Ok(nice)
}

/// The calling thread's niceness.
pub(crate) fn own_nice() -> Option<i32> {
    rustix::process::getpriority_process(None).ok()
}

/// Puts the calling thread under `SCHED_FIFO` at [`WORLD_FIFO_PRIORITY`]. The world's loop
/// sleeps on its timer (free mode) or in its wait set (lock-step) between ticks, so it takes a
/// core only for its own work per tick.
pub fn fifo_self() -> Result<(), SchedError> {
    let refused = |reason: String| SchedError::Fifo {
        priority: WORLD_FIFO_PRIORITY,
        reason,
    };
    let value = ThreadPriorityValue::try_from(WORLD_FIFO_PRIORITY).map_err(refused)?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| refused(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raising_the_niceness_is_permitted_and_takes_effect() {
        // in a thread of its own: Linux applies it to the calling thread only, so the test
        // binary's other threads keep theirs
        let (before, after) = std::thread::spawn(|| {
            let before = own_nice().expect("getpriority");
            nice_self((before + 3).min(19)).expect("raising the niceness is always allowed");
            (before, own_nice())
        })
        .join()
        .expect("thread");
        assert_eq!(after, Some((before + 3).min(19)));
    }

    #[test]
    fn the_niceness_is_raised_from_the_inherited_one() {
        let (before, raised, after) = std::thread::spawn(|| {
            let before = own_nice().expect("getpriority");
            let raised = raise_nice(2).expect("raising is always allowed");
            (before, raised, own_nice())
        })
        .join()
        .expect("thread");
        assert_eq!(raised, (before + 2).min(19));
        assert_eq!(after, Some(raised));
    }

    #[test]
    fn fifo_is_granted_or_refused_with_the_reason() {
        match std::thread::spawn(fifo_self).join().expect("thread") {
            Ok(()) => {}
            Err(e) => assert!(e.to_string().contains("CAP_SYS_NICE"), "{e}"),
        }
    }
}
