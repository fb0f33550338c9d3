//! The per-join message seal. Zenoh's user/password authentication decides who may open a
//! session; it does not say which session published a sample. Anyone holding the run's
//! credentials file (a second bridge, a stolen copy) could otherwise publish `Up` states for
//! the remote agents or `Down` ticks toward the remote host. So the hub makes a fresh 32-byte
//! key when the one bridge joins and hands it over in the [`crate::wire::Welcome`] reply (a
//! query reply goes to the querier only, and the hub answers one join per run); from then on
//! every message on `up` and `down` is sealed:
//!
//! frame = seq (8 bytes, little-endian) ‖ tag (32 bytes) ‖ payload,
//! tag = HMAC-SHA3-256(key, direction ‖ seq ‖ payload),
//!
//! and the receiver accepts a frame only if its tag verifies and its seq is above the last one
//! accepted in that direction. A forged frame fails the tag; a sniffed frame replayed later, or
//! on the other key, fails the seq or the direction. What is refused is counted and logged.
//! Confidentiality is not the point: a foreign session with the credentials can still read the
//! (unencrypted) samples; TLS would be the next step.
use hmac::{Hmac, Mac};
use sha3::Sha3_256;
use std::io::Read;
use std::sync::atomic::{AtomicU64, Ordering};

type HmacSha3 = Hmac<Sha3_256>;

/// Bytes of the seal in front of every payload: seq and tag.
pub const HEADER: usize = 8 + 32;

/// Which way a frame goes; part of the tag, so a frame cannot be replayed the other way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dir {
    /// Hub → remote host.
    Down = 1,
    /// Remote host → hub.
    Up = 2,
}

/// Why a frame was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    #[error("shorter than the {HEADER}-byte seal ({0} bytes)")]
    Short(usize),
    #[error("bad tag: not sealed with this run's key")]
    Tag,
    #[error("seq {got} not above {last}: a replay")]
    Replay { got: u64, last: u64 },
}

/// A sealing key and the two sequence counters of one side.
#[derive(Debug)]
pub struct Seal {
    key: [u8; 32],
    sent: AtomicU64,
    accepted: AtomicU64,
}

impl Seal {
    /// A fresh key from the kernel's random source.
    pub fn fresh() -> std::io::Result<Self> {
        let mut key = [0u8; 32];
        std::fs::File::open("/dev/urandom")?.read_exact(&mut key)?;
        Ok(Self::from_key(key))
    }

    pub fn from_key(key: [u8; 32]) -> Self {
        Self {
            key,
            sent: AtomicU64::new(0),
            accepted: AtomicU64::new(0),
        }
    }

    /// The key, for the one Welcome that hands it over.
    pub fn key(&self) -> [u8; 32] {
        self.key
    }

    fn tag(&self, dir: Dir, seq: u64, payload: &[u8]) -> HmacSha3 {
        // HMAC takes keys of any length: this cannot fail
        let mut m = <HmacSha3 as Mac>::new_from_slice(&self.key).expect("any key length");
        m.update(&[dir as u8]);
        m.update(&seq.to_le_bytes());
        m.update(payload);
        m
    }

    /// `payload` sealed with the next seq of this side.
    pub fn seal(&self, dir: Dir, payload: &[u8]) -> Vec<u8> {
        let seq = self.sent.fetch_add(1, Ordering::SeqCst) + 1;
        let tag = self.tag(dir, seq, payload).finalize().into_bytes();
        let mut out = Vec::with_capacity(HEADER + payload.len());
        out.extend_from_slice(&seq.to_le_bytes());
        out.extend_from_slice(&tag);
        out.extend_from_slice(payload);
        out
    }

    /// The payload of `frame` if it is sealed with this key for `dir` and newer than the last
    /// accepted one (the tag is checked first, so a forged high seq cannot block the real ones).
    pub fn open<'a>(&self, dir: Dir, frame: &'a [u8]) -> Result<&'a [u8], Refused> {
        if frame.len() < HEADER {
            return Err(Refused::Short(frame.len()));
        }
        let (head, payload) = frame.split_at(HEADER);
        let mut seq = [0u8; 8];
        seq.copy_from_slice(&head[..8]);
        let seq = u64::from_le_bytes(seq);
        self.tag(dir, seq, payload)
            .verify_slice(&head[8..])
            .map_err(|_| Refused::Tag)?;
        let last = self.accepted.fetch_max(seq, Ordering::SeqCst);
        if seq <= last {
            return Err(Refused::Replay { got: seq, last });
        }
        Ok(payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forged_replayed_and_turned_frames_are_refused() {
        let hub = Seal::from_key([7; 32]);
        let remote = Seal::from_key([7; 32]);
        let a = hub.seal(Dir::Down, b"tick 1");
        let b = hub.seal(Dir::Down, b"tick 2");
        assert_eq!(remote.open(Dir::Down, &a), Ok(&b"tick 1"[..]));
        // the same frame again, or an older one after a newer: replays
        assert!(matches!(
            remote.open(Dir::Down, &a),
            Err(Refused::Replay { .. })
        ));
        assert_eq!(remote.open(Dir::Down, &b), Ok(&b"tick 2"[..]));
        // sealed for the other direction
        let up = hub.seal(Dir::Up, b"x");
        assert_eq!(remote.open(Dir::Down, &up), Err(Refused::Tag));
        // another key, a flipped payload bit, a forged huge seq, garbage
        let other = Seal::from_key([8; 32]).seal(Dir::Down, b"tick 9");
        assert_eq!(remote.open(Dir::Down, &other), Err(Refused::Tag));
        let mut c = hub.seal(Dir::Down, b"tick 3");
        let last = c.len() - 1;
        c[last] ^= 1;
        assert_eq!(remote.open(Dir::Down, &c), Err(Refused::Tag));
        let mut d = hub.seal(Dir::Down, b"tick 4");
        d[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(remote.open(Dir::Down, &d), Err(Refused::Tag));
        assert_eq!(remote.open(Dir::Down, b"junk"), Err(Refused::Short(4)));
        // the forgeries moved nothing: the next real frame still opens
        let e = hub.seal(Dir::Down, b"tick 5");
        assert_eq!(remote.open(Dir::Down, &e), Ok(&b"tick 5"[..]));
    }
}
