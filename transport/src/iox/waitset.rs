//! One iceoryx2 wait set per endpoint, attached once at start-up: the listener's socket then
//! stays in one mode (drained only with `try_wait`, woken only through epoll), instead of
//! toggling between blocking and non-blocking on every wait (2 `fcntl` + `setsockopt` each).
//!
//! The runtime's way to block on an event, in three calls: [`attach_once`] at start-up, then
//! per wait [`drain`] (what is pending, without blocking) and [`wait_once`] (epoll) until the
//! drain finds what the caller waits for. The agents' `tick` and the world's `ready` wait this
//! way, and so does the event-only floor of `bench scaling`, so it measures the same path.
//!
//! **Block only after a drain that delivered nothing.** iceoryx2's socket event keeps a
//! per-listener state (idle → pending → notified) and a notifier sends no wake-up datagram
//! while the state says "notified". A drain resets the state, then empties the socket, then
//! reads the event bits; a notification that lands between the reset and the emptying leaves
//! the state "notified" with an empty socket, so the *next* notifier sends nothing and a wait
//! in the wait set, which polls the socket and not the state, would sleep through it (until its
//! deadline; `Listener::timed_wait` looks at the state first and returns). That notification's bit is set before its
//! datagram is sent and read after the socket is emptied, so such a drain always delivers at
//! least one event: after a drain that delivered events, drain again (which resets the state)
//! instead of blocking; after one that delivered nothing, blocking is safe.
use super::IoxError;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::{ipc, CallbackProgression, SignalHandlingMode};
use iceoryx2::waitset::{WaitSet, WaitSetBuilder, WaitSetRunError};
use std::time::Duration;

/// A wait set holding `listener` for the endpoint's lifetime.
///
/// `attach_notification` returns a guard that borrows both the wait set and the listener and
/// detaches on drop; the endpoint owns both, so the guard is forgotten instead: the listener
/// stays attached until its socket is closed, which removes it from the epoll set (epoll(7)).
/// The endpoint must declare its listener field before its wait set, so it drops first.
/// Signal handling is left to the process (its own SIGTERM/SIGINT handler), not to iceoryx2.
pub fn attach_once(
    listener: &Listener<ipc::Service>,
    name: &str,
) -> Result<WaitSet<ipc::Service>, IoxError> {
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IoxError::wait(name, format!("wait set: {e:?}")))?;
    let guard = waitset
        .attach_notification(listener)
        .map_err(|e| IoxError::wait(name, format!("attach to the wait set: {e:?}")))?;
    std::mem::forget(guard);
    Ok(waitset)
}

/// Blocks in `waitset` until an attachment is readable or `timeout` passes; `Ok(true)` when one
/// fired. A signal interrupting the wait (SIGSTOP/SIGCONT of this process, a straggler fault)
/// is a spurious wake-up, `Ok(false)`, not an error.
pub fn wait_once(
    waitset: &WaitSet<ipc::Service>,
    timeout: Duration,
    name: &str,
) -> Result<bool, IoxError> {
    let mut fired = false;
    match waitset.wait_and_process_once_with_timeout(
        |_| {
            fired = true;
            CallbackProgression::Continue
        },
        timeout,
    ) {
        Ok(_) => Ok(fired),
        Err(
            e @ (WaitSetRunError::InsufficientPermissions
            | WaitSetRunError::InternalError
            | WaitSetRunError::NoAttachments),
        ) => Err(IoxError::wait(name, format!("{e:?}"))),
    }
}

/// Consumes the pending notifications of `listener` without blocking (its socket stays
/// non-blocking: no `fcntl`), calling `on_event` with each one's id; returns how many it
/// delivered. Only after a drain that returned 0 may the caller block in [`wait_once`]
/// (module docs). A signal interrupting the drain leaves the rest for the next one.
pub fn drain(
    listener: &Listener<ipc::Service>,
    name: &str,
    mut on_event: impl FnMut(EventId),
) -> Result<usize, IoxError> {
    let mut delivered = 0usize;
    match listener.try_wait(|a| {
        delivered += 1;
        on_event(a.id)
    }) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(delivered),
        Err(e) => Err(IoxError::wait(name, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iox::{RunNamespace, Services};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Barrier};
    use std::time::Instant;

    /// Several notifiers answer at once, round after round, and the listener collects them
    /// with the rule above: no round may lose an answer to a wake-up that was never sent.
    #[test]
    fn concurrent_answers_are_all_collected_without_a_timeout() {
        let (k, rounds) = (6usize, 5_000usize);
        let run = format!("wst{:x}", std::process::id() & 0xffffff);
        let ns = RunNamespace::new(&run).expect("namespace");
        let spec = Services::for_agents(k).ready();
        let lost = {
            let node = ns.node("world").expect("node");
            let ready = spec
                .builder(&node, &ns)
                .expect("builder")
                .create()
                .expect("ready");
            let listener = ready.listener_builder().create().expect("listener");
            let ws = attach_once(&listener, "ready").expect("wait set");
            let start = Arc::new(Barrier::new(k + 1));
            let stop = Arc::new(AtomicBool::new(false));
            let answerers: Vec<_> = (0..k)
                .map(|i| {
                    let (start, stop, ns, spec) =
                        (start.clone(), stop.clone(), ns.clone(), spec.clone());
                    std::thread::spawn(move || {
                        let node = ns.node(&format!("agent-{i}")).expect("node");
                        let ready = spec
                            .builder(&node, &ns)
                            .expect("builder")
                            .open()
                            .expect("open");
                        let notifier = ready
                            .notifier_builder()
                            .default_event_id(EventId::new(i))
                            .create()
                            .expect("notifier");
                        loop {
                            start.wait();
                            if stop.load(Ordering::SeqCst) {
                                return;
                            }
                            notifier.notify().expect("notify");
                        }
                    })
                })
                .collect();
            let (mut lost, mut seen) = (0usize, vec![0usize; k]);
            for r in 1..=rounds {
                start.wait();
                let (mut got, until) = (0usize, Instant::now() + Duration::from_secs(2));
                loop {
                    let delivered = drain(&listener, "ready", |id| {
                        if std::mem::replace(&mut seen[id.as_value()], r) != r {
                            got += 1;
                        }
                    })
                    .expect("drain");
                    let now = Instant::now();
                    if got == k || now >= until {
                        lost += usize::from(got < k);
                        break;
                    }
                    if delivered == 0 {
                        wait_once(&ws, until - now, "ready").expect("wait");
                    }
                }
            }
            stop.store(true, Ordering::SeqCst);
            start.wait();
            for a in answerers {
                a.join().expect("answerer");
            }
            lost
        };
        ns.remove_all().expect("remove the namespace");
        assert_eq!(lost, 0, "rounds that timed out: {lost} of {rounds}");
    }
}
