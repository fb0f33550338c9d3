//! One iceoryx2 wait set per endpoint, attached once at start-up: the listener's socket then
//! stays in one mode (drained only with `try_wait`, woken only through epoll), instead of
//! toggling between blocking and non-blocking on every wait (2 `fcntl` + `setsockopt` each).
//!
//! The runtime's way to block on an event, in three calls: [`attach_once`] at start-up, then
//! per wait [`drain`] (what is pending, without blocking) and [`wait_once`] (epoll) until the
//! drain finds what the caller waits for. The agents' `tick` and the world's `ready` wait this
//! way, and so does the event-only floor of `bench scaling`, so it measures the same path.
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
/// non-blocking: no `fcntl`), calling `on_event` with each one's id. A signal interrupting the
/// drain leaves the rest for the next one.
pub fn drain(
    listener: &Listener<ipc::Service>,
    name: &str,
    mut on_event: impl FnMut(EventId),
) -> Result<(), IoxError> {
    match listener.try_wait(|a| on_event(a.id)) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(IoxError::wait(name, e)),
    }
}
