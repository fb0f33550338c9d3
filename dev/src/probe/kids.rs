//! The probe's child processes: the originator starts the hub relay (or, for the one-host
//! row, the peer), the peer starts the remote relay, so each host's processes share that
//! host's `/dev/shm` and the parent can remove the probe's iceoryx2 files once they ended.
//! A child carries the orphan guard's variable (it dies with its parent) and is killed and
//! reaped if its parent gives up on it: nothing outlives the probe.
use ringswarm_bridge::BridgeError;
use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A running child and the lines of its stdout (each also printed on ours as it comes).
pub(crate) struct Kid {
    child: Option<Child>,
    lines: mpsc::Receiver<String>,
    what: String,
}

impl Kid {
    /// `ringswarm-bridge probe ARGS…` as a child.
    pub fn spawn(what: &str, args: &[String]) -> Result<Self, BridgeError> {
        let bad = |e: std::io::Error| BridgeError::Protocol(format!("starting the {what}: {e}"));
        let exe = std::env::current_exe().map_err(bad)?;
        let mut child = Command::new(exe)
            .arg("probe")
            .args(args)
            .env(
                ringswarm_rt::guard::PARENT_ENV,
                std::process::id().to_string(),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(bad)?;
        let (tx, lines) = mpsc::channel();
        if let Some(out) = child.stdout.take() {
            std::thread::Builder::new()
                .name("child-stdout".into())
                .spawn(move || {
                    for l in std::io::BufReader::new(out).lines() {
                        let Ok(l) = l else { break };
                        println!("{l}");
                        if tx.send(l).is_err() {
                            break;
                        }
                    }
                })
                .map_err(bad)?;
        }
        Ok(Self {
            child: Some(child),
            lines,
            what: what.to_string(),
        })
    }

    /// Waits up to `timeout` for a JSON line whose `event` is `event`.
    pub fn wait_event(
        &self,
        event: &str,
        timeout: Duration,
    ) -> Result<serde_json::Value, BridgeError> {
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) {
                        if v["event"] == event {
                            return Ok(v);
                        }
                    }
                }
                Err(_) => break,
            }
        }
        Err(BridgeError::Protocol(format!(
            "the {} said no {event:?} within {timeout:?}",
            self.what
        )))
    }

    /// Waits up to `timeout` for the child to end (a 20 ms sleep between looks), kills it
    /// if it does not; its last JSON line with `event` = `event`, if it ended well.
    pub fn finish(
        mut self,
        event: &str,
        timeout: Duration,
    ) -> Result<Option<serde_json::Value>, BridgeError> {
        let Some(mut child) = self.child.take() else {
            return Ok(None);
        };
        let deadline = Instant::now() + timeout;
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                other => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(BridgeError::Protocol(format!(
                        "the {} did not end within {timeout:?} ({other:?}): killed",
                        self.what
                    )));
                }
            }
        };
        // the reader ends at the pipe's end, which follows the child's exit
        let mut last = None;
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(2)) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) {
                if v["event"] == event {
                    last = Some(v);
                }
            }
        }
        if !status.success() {
            return Err(BridgeError::Protocol(format!(
                "the {} ended with {status}",
                self.what
            )));
        }
        Ok(last)
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
