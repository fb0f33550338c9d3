//! What both ends of the Unix-socket transport (`runtime.transport = "uds"`, ARCHITECTURE.md, "iceoryx2 services") agree
//! on besides the frames ([`ringswarm_proto::frame`]): where the world's socket is, how often an agent
//! that lost it tries again, and the errors, each naming the socket and the peer.
pub mod agent;
pub mod world;

use crate::iox::RunNamespace;
use ringswarm_proto::frame::FrameError;
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// File name of the world's listening socket inside the run's root.
pub(crate) const SOCKET_FILE: &str = "world.sock";

/// An agent that lost (or never reached) the world tries to reconnect at most this often: the
/// same period at which it republishes its state while it holds (`process::Options`), so a
/// resumed coordinator has every live agent back within one period.
pub const RECONNECT_EVERY: Duration = Duration::from_millis(250);

/// The world's socket of run `ns`: `<root>/world.sock`, inside the directory the launcher
/// claims and removes at the end of the run (so a finished run leaves no socket behind).
/// `/dev/shm/iox2rs/<run≤16>/world.sock` is far below the 108 bytes of `sun_path`.
pub fn socket_path(ns: &RunNamespace) -> PathBuf {
    ns.root().join(SOCKET_FILE)
}

/// Everything that can go wrong on the Unix-socket transport.
#[derive(Debug, thiserror::Error)]
pub enum UdsError {
    #[error("uds {}: {what}: {source}", path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: io::Error,
    },
    #[error("uds {}: {peer}: bad frame: {source}", path.display())]
    Frame {
        path: PathBuf,
        peer: String,
        #[source]
        source: FrameError,
    },
    #[error("uds {}: {peer}: {reason}", path.display())]
    Protocol {
        path: PathBuf,
        peer: String,
        reason: String,
    },
    #[error("uds {}: {reason} (gave up after {waited:.1?})", path.display())]
    Timeout {
        path: PathBuf,
        reason: String,
        waited: Duration,
    },
    #[error("uds {}: {reason}", path.display())]
    Setup { path: PathBuf, reason: String },
}

impl UdsError {
    pub fn io(path: &Path, what: &'static str, source: io::Error) -> Self {
        UdsError::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    }
    pub fn frame(path: &Path, peer: impl Into<String>, source: FrameError) -> Self {
        UdsError::Frame {
            path: path.to_path_buf(),
            peer: peer.into(),
            source,
        }
    }
    pub fn protocol(path: &Path, peer: impl Into<String>, reason: impl Into<String>) -> Self {
        UdsError::Protocol {
            path: path.to_path_buf(),
            peer: peer.into(),
            reason: reason.into(),
        }
    }
    pub(crate) fn setup(path: &Path, reason: impl Into<String>) -> Self {
        UdsError::Setup {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_socket_lives_in_the_run_root() {
        let ns = RunNamespace::new("a234567890123456").expect("ns");
        let p = socket_path(&ns);
        assert!(p.starts_with(ns.root()));
        assert!(p.as_os_str().len() < 100, "{p:?}");
        let e = UdsError::protocol(&p, "agent 3", "sent a Tick");
        assert!(e.to_string().contains("world.sock") && e.to_string().contains("agent 3"));
    }
}
