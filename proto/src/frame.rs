//! The wire format of the Unix-socket transport (`runtime.transport = "uds"`, ARCHITECTURE.md, "iceoryx2 services"): a
//! stream of frames, each a `u32` little-endian body length followed by the body, one
//! [`Frame`] encoded with [`crate::codec`] (bincode, standard configuration).
//!
//! Why this shape:
//! - One enum for both directions keeps a single decoder per stream and makes a frame sent the
//!   wrong way a protocol error the receiver can name, not a misparse.
//! - The payloads that are large or sent to many peers (sector entries, the four field arrays,
//!   the parameter blob) are [`Cow`]s: the world encodes them straight from its own buffers
//!   (borrowed, no copy), a decoder gets them owned (one allocation per array, none per entry).
//! - The length prefix lets a reader check the size *before* buffering a body: a body longer
//!   than [`MAX_FRAME`] or empty is an error at once ([`FrameError::TooLarge`],
//!   [`FrameError::Empty`]), so a garbled or hostile peer cannot make the reader allocate
//!   without bound. A body that does not decode, or decodes with bytes left over, is an error
//!   too; nothing here panics on input.
use crate::codec::{self, CodecError};
use crate::msg::{AgentState, FieldsHeader, SectorEntry, Tick};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

pub use crate::codec::MAX_FRAME;

/// Bytes of the length prefix.
pub(crate) const LEN_PREFIX: usize = 4;
/// Version of this protocol, exchanged in [`Frame::Hello`] and [`Frame::Welcome`]; bump on any
/// change of [`Frame`] or of the messages it carries.
pub const PROTO: u32 = 1;

// A subscription is a bit set of sectors.
const _: () = assert!(ringswarm_model::sectors::MAX_SECTORS <= 64);

/// One message of the Unix-socket transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Frame<'a> {
    // --- world → agent ---
    /// First reply to [`Frame::Hello`]: what the world was created for (the agent checks N, as
    /// it checks the tick service's attributes on iceoryx2), and S and M.
    Welcome {
        proto: u32,
        n_agents: u32,
        sectors: u32,
        grid: u32,
    },
    /// The mission-parameter blob (bincode [`crate::config::AgentConfig`]), sent after
    /// `Welcome` on every connection (so a late joiner and a reconnecting agent get it).
    Params(Cow<'a, [u8]>),
    /// The mission fields: the header and the four grid arrays.
    Fields {
        header: FieldsHeader,
        vd: Cow<'a, [f64]>,
        fhat_rhod: Cow<'a, [f64]>,
        pd: Cow<'a, [f64]>,
        jd: Cow<'a, [f64]>,
    },
    /// One sector's snapshot for `tick`.
    Sector {
        s: u32,
        tick: u64,
        entries: Cow<'a, [SectorEntry]>,
    },
    /// The tick that makes the snapshots before it on the stream current.
    Tick(Tick),
    // --- agent → world ---
    /// First frame of a connection: who is speaking. `joining`: a late or restarted agent
    /// (informational; the state's flags are what the world acts on).
    Hello {
        proto: u32,
        id: u32,
        n_agents: u32,
        joining: bool,
    },
    /// The sectors this agent wants snapshots of from now on: bit s = sector s. Replaces the
    /// previous set.
    Subscribe { sectors: u64 },
    /// The agent's state.
    State(AgentState),
}

impl Frame<'_> {
    /// The variant's name, for errors and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Frame::Welcome { .. } => "Welcome",
            Frame::Params(_) => "Params",
            Frame::Fields { .. } => "Fields",
            Frame::Sector { .. } => "Sector",
            Frame::Tick(_) => "Tick",
            Frame::Hello { .. } => "Hello",
            Frame::Subscribe { .. } => "Subscribe",
            Frame::State(_) => "State",
        }
    }
}

/// Why a frame could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("frame of {len} bytes exceeds the limit of {max}")]
    TooLarge { len: usize, max: usize },
    #[error("empty frame (length prefix 0)")]
    Empty,
    #[error("stream ended inside a frame ({have} bytes of it buffered)")]
    Truncated { have: usize },
    #[error("frame body: {0}")]
    Codec(#[from] CodecError),
}

/// Appends `frame`, length prefix and body, to `out`; returns the bytes appended. On error
/// `out` is left as it was.
pub fn encode_into(frame: &Frame<'_>, out: &mut Vec<u8>) -> Result<usize, FrameError> {
    let at = out.len();
    out.extend_from_slice(&[0; LEN_PREFIX]);
    let body = match codec::encode_frame_into(frame, out) {
        Ok(n) => n,
        Err(e) => {
            out.truncate(at);
            return Err(e.into());
        }
    };
    if body > MAX_FRAME {
        out.truncate(at);
        return Err(FrameError::TooLarge {
            len: body,
            max: MAX_FRAME,
        });
    }
    // body ≤ MAX_FRAME < 2³²
    out[at..at + LEN_PREFIX].copy_from_slice(&(body as u32).to_le_bytes());
    Ok(LEN_PREFIX + body)
}

/// `frame` as one length-prefixed buffer.
pub fn encode(frame: &Frame<'_>) -> Result<Vec<u8>, FrameError> {
    let mut out = Vec::new();
    encode_into(frame, &mut out)?;
    Ok(out)
}

/// Decodes one frame body (without its prefix).
pub fn decode(body: &[u8]) -> Result<Frame<'static>, FrameError> {
    if body.is_empty() {
        return Err(FrameError::Empty);
    }
    if body.len() > MAX_FRAME {
        return Err(FrameError::TooLarge {
            len: body.len(),
            max: MAX_FRAME,
        });
    }
    Ok(codec::decode_frame(body)?)
}

/// Read side of a frame stream: bytes are read straight into its buffer ([`FrameBuf::spare`],
/// [`FrameBuf::filled`]), complete frames come out of [`FrameBuf::next_frame`]. One buffer per
/// connection, reused for its lifetime: one `read` takes whatever the socket holds (a whole
/// tick's frames, typically), and a frame split across reads waits for the rest.
#[derive(Debug)]
pub struct FrameBuf {
    buf: Vec<u8>,
    start: usize,
    end: usize,
}

impl Default for FrameBuf {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameBuf {
    /// Space offered to one read at least: a tick's frames for a few hundred neighbours.
    pub const MIN_READ: usize = 64 * 1024;

    pub fn new() -> Self {
        Self {
            buf: vec![0; Self::MIN_READ],
            start: 0,
            end: 0,
        }
    }

    /// Bytes buffered that are not a complete frame yet (or not consumed yet).
    pub fn buffered(&self) -> usize {
        self.end - self.start
    }

    /// Forgets everything buffered (a new connection).
    pub fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
    }

    /// The free space after the buffered bytes, at least [`FrameBuf::MIN_READ`] long and large
    /// enough for the frame in progress. Moves a partial frame to the front (rarely: only
    /// when a read ended inside a frame near the end of the buffer).
    pub fn spare(&mut self) -> &mut [u8] {
        if self.start == self.end {
            self.start = 0;
            self.end = 0;
        }
        let have = self.end - self.start;
        // the frame in progress, if its prefix is in (an oversized one is refused by
        // `next_frame` before anyone reads for it)
        let frame = if have >= LEN_PREFIX {
            LEN_PREFIX + (self.prefix() as usize).min(MAX_FRAME)
        } else {
            0
        };
        let need = frame.max(have + Self::MIN_READ);
        if self.buf.len() - self.start < need {
            self.buf.copy_within(self.start..self.end, 0);
            self.start = 0;
            self.end = have;
            if self.buf.len() < need {
                let doubled = (2 * self.buf.len()).min(LEN_PREFIX + MAX_FRAME + Self::MIN_READ);
                self.buf.resize(need.max(doubled), 0);
            }
        }
        &mut self.buf[self.end..]
    }

    /// `n` bytes were read into [`FrameBuf::spare`].
    pub fn filled(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    fn prefix(&self) -> u32 {
        let mut p = [0u8; LEN_PREFIX];
        p.copy_from_slice(&self.buf[self.start..self.start + LEN_PREFIX]);
        u32::from_le_bytes(p)
    }

    /// The next complete frame, `Ok(None)` if more bytes are needed. After an error the stream
    /// cannot be resynchronised: drop the connection.
    pub fn next_frame(&mut self) -> Result<Option<Frame<'static>>, FrameError> {
        let have = self.end - self.start;
        if have < LEN_PREFIX {
            return Ok(None);
        }
        let len = self.prefix() as usize;
        if len == 0 {
            return Err(FrameError::Empty);
        }
        if len > MAX_FRAME {
            return Err(FrameError::TooLarge {
                len,
                max: MAX_FRAME,
            });
        }
        if have < LEN_PREFIX + len {
            return Ok(None);
        }
        let body = self.start + LEN_PREFIX..self.start + LEN_PREFIX + len;
        let frame = decode(&self.buf[body])?;
        self.start += LEN_PREFIX + len;
        Ok(Some(frame))
    }

    /// At the end of the stream: an error if it ended inside a frame.
    pub fn finish(&self) -> Result<(), FrameError> {
        match self.buffered() {
            0 => Ok(()),
            have => Err(FrameError::Truncated { have }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entries(n: usize) -> Vec<SectorEntry> {
        (0..n)
            .map(|i| SectorEntry {
                id: i as u32,
                flags: (i % 3) as u32,
                x: -3.0 + i as f64 * 0.01,
                mass: i as i64 - 2,
                v_world: 0.5 * i as f64,
            })
            .collect()
    }

    fn samples() -> Vec<Frame<'static>> {
        let grid = 16;
        let arr = |k: f64| Cow::Owned((0..grid).map(|i| k * i as f64).collect::<Vec<f64>>());
        vec![
            Frame::Welcome {
                proto: PROTO,
                n_agents: 100,
                sectors: 8,
                grid: 512,
            },
            Frame::Params(Cow::Owned(b"scenario".to_vec())),
            Frame::Fields {
                header: FieldsHeader {
                    version: 1 << 33,
                    tick: 17,
                    x_c: -1.5,
                    n_live: 99,
                    grid: grid as u32,
                },
                vd: arr(1.0),
                fhat_rhod: arr(-2.0),
                pd: arr(0.25),
                jd: arr(0.0),
            },
            Frame::Sector {
                s: 3,
                tick: u64::MAX - 1,
                entries: Cow::Owned(entries(50)),
            },
            Frame::Sector {
                s: 0,
                tick: 0,
                entries: Cow::Owned(Vec::new()),
            },
            Frame::Tick(Tick {
                tick: 5,
                t: 0.005,
                n_live: 30,
                stop: 1,
                fields_version: 7,
                sent_ns: 1_700_000_000_000_000_000,
            }),
            Frame::Hello {
                proto: PROTO,
                id: 42,
                n_agents: 100,
                joining: true,
            },
            Frame::Subscribe { sectors: 0b1011 },
            Frame::State(AgentState {
                id: 9,
                flags: 2,
                tick: 3,
                x: f64::NAN,
                mass: -4,
            }),
        ]
    }

    /// NaN ≠ NaN: compare through the encoding.
    fn same(a: &Frame<'_>, b: &Frame<'_>) -> bool {
        encode(a).expect("encode") == encode(b).expect("encode")
    }

    #[test]
    fn every_kind_round_trips() {
        for f in samples() {
            let bytes = encode(&f).expect("encode");
            let len = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize;
            assert_eq!(len + LEN_PREFIX, bytes.len());
            let back = decode(&bytes[LEN_PREFIX..]).expect("decode");
            assert_eq!(back.kind(), f.kind());
            assert!(same(&back, &f), "{f:?} -> {back:?}");
        }
    }

    #[test]
    fn borrowed_payloads_encode_like_owned_ones() {
        let e = entries(10);
        let borrowed = Frame::Sector {
            s: 1,
            tick: 2,
            entries: Cow::Borrowed(&e),
        };
        let owned = Frame::Sector {
            s: 1,
            tick: 2,
            entries: Cow::Owned(e.clone()),
        };
        assert_eq!(encode(&borrowed).expect("b"), encode(&owned).expect("o"));
        match decode(&encode(&borrowed).expect("b")[LEN_PREFIX..]).expect("decode") {
            Frame::Sector { entries, .. } => assert_eq!(&entries[..], &e[..]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_stream_split_anywhere_yields_the_same_frames() {
        let mut stream = Vec::new();
        for f in samples() {
            encode_into(&f, &mut stream).expect("encode");
        }
        for chunk in [1, 3, 7, 64, 1000, stream.len()] {
            let mut fb = FrameBuf::new();
            let mut got = Vec::new();
            for piece in stream.chunks(chunk) {
                let spare = fb.spare();
                spare[..piece.len()].copy_from_slice(piece);
                fb.filled(piece.len());
                while let Some(f) = fb.next_frame().expect("frame") {
                    got.push(f);
                }
            }
            fb.finish().expect("nothing left");
            let want = samples();
            assert_eq!(got.len(), want.len(), "chunk {chunk}");
            for (a, b) in got.iter().zip(&want) {
                assert!(same(a, b), "chunk {chunk}");
            }
        }
    }

    #[test]
    fn a_large_frame_grows_the_buffer() {
        let f = Frame::Sector {
            s: 0,
            tick: 1,
            entries: Cow::Owned(entries(20_000)),
        };
        let bytes = encode(&f).expect("encode");
        assert!(bytes.len() > FrameBuf::MIN_READ);
        let mut fb = FrameBuf::new();
        let mut off = 0;
        let mut got = None;
        while got.is_none() {
            let spare = fb.spare();
            let n = spare.len().min(bytes.len() - off).min(10_000);
            spare[..n].copy_from_slice(&bytes[off..off + n]);
            off += n;
            fb.filled(n);
            got = fb.next_frame().expect("frame");
        }
        assert!(same(&got.expect("frame"), &f));
    }

    #[test]
    fn truncated_frames_are_errors() {
        for f in samples() {
            let bytes = encode(&f).expect("encode");
            let body = &bytes[LEN_PREFIX..];
            for cut in 1..body.len() {
                assert!(decode(&body[..cut]).is_err(), "{} cut at {cut}", f.kind());
            }
            // the stream ends inside the frame
            let mut fb = FrameBuf::new();
            let n = bytes.len() - 1;
            fb.spare()[..n].copy_from_slice(&bytes[..n]);
            fb.filled(n);
            assert!(fb.next_frame().expect("incomplete, not an error").is_none());
            assert!(matches!(fb.finish(), Err(FrameError::Truncated { .. })));
        }
        // trailing bytes inside a frame's length
        let mut bytes = encode(&samples()[5]).expect("encode");
        bytes.push(0);
        let len = (bytes.len() - LEN_PREFIX) as u32;
        bytes[..LEN_PREFIX].copy_from_slice(&len.to_le_bytes());
        let mut fb = FrameBuf::new();
        fb.spare()[..bytes.len()].copy_from_slice(&bytes);
        fb.filled(bytes.len());
        assert!(matches!(
            fb.next_frame(),
            Err(FrameError::Codec(CodecError::Trailing(1)))
        ));
    }

    #[test]
    fn oversized_and_empty_frames_are_refused_before_buffering() {
        for len in [MAX_FRAME as u32 + 1, u32::MAX] {
            let mut fb = FrameBuf::new();
            fb.spare()[..LEN_PREFIX].copy_from_slice(&len.to_le_bytes());
            fb.filled(LEN_PREFIX);
            assert!(matches!(fb.next_frame(), Err(FrameError::TooLarge { .. })));
            // and asking for space does not allocate for it
            assert!(fb.spare().len() < 2 * MAX_FRAME);
        }
        let mut fb = FrameBuf::new();
        fb.spare()[..LEN_PREFIX].copy_from_slice(&0u32.to_le_bytes());
        fb.filled(LEN_PREFIX);
        assert!(matches!(fb.next_frame(), Err(FrameError::Empty)));
        assert!(matches!(decode(&[]), Err(FrameError::Empty)));
        // encoding refuses a frame beyond the limit too
        let huge = vec![0.0f64; MAX_FRAME / 8 + 1];
        let f = Frame::Fields {
            header: FieldsHeader::default(),
            vd: Cow::Borrowed(&huge),
            fhat_rhod: Cow::Borrowed(&[]),
            pd: Cow::Borrowed(&[]),
            jd: Cow::Borrowed(&[]),
        };
        let mut out = vec![1, 2, 3];
        assert!(matches!(
            encode_into(&f, &mut out),
            Err(FrameError::TooLarge { .. })
        ));
        assert_eq!(out, [1, 2, 3], "left as it was");
    }

    #[test]
    fn garbage_never_panics() {
        // a small xorshift: deterministic garbage of every length up to 300 bytes, plus
        // valid frames with one byte flipped
        let mut r: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            r
        };
        for len in 1..300 {
            for _ in 0..20 {
                let body: Vec<u8> = (0..len).map(|_| next() as u8).collect();
                let _ = decode(&body);
                let mut fb = FrameBuf::new();
                let mut framed = (len as u32).to_le_bytes().to_vec();
                framed.extend_from_slice(&body);
                fb.spare()[..framed.len()].copy_from_slice(&framed);
                fb.filled(framed.len());
                let _ = fb.next_frame();
            }
        }
        for f in samples() {
            let bytes = encode(&f).expect("encode");
            for i in LEN_PREFIX..bytes.len() {
                let mut b = bytes[LEN_PREFIX..].to_vec();
                b[i - LEN_PREFIX] ^= (next() as u8) | 1;
                let _ = decode(&b);
            }
        }
    }
}
