//! The one codec module: bincode 2 with serde, a fixed configuration and a size limit, so
//! every blob on the wire (the mission parameters, and the frame bodies of the Unix-socket
//! transport, [`crate::frame`]) is encoded and decoded the same way.
use serde::{de::DeserializeOwned, Serialize};

/// Largest blob we accept (the scenario is a few hundred bytes).
pub const MAX_BLOB: usize = 1 << 20;

#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("encode: {0}")]
    Encode(#[from] bincode::error::EncodeError),
    #[error("decode: {0}")]
    Decode(#[from] bincode::error::DecodeError),
    #[error("decode: {0} trailing bytes")]
    Trailing(usize),
}

/// Largest frame body of the Unix-socket transport: the mission fields at the schema's largest
/// grid (4 · 65536 f64 = 2 MiB) fit with room to spare; a sector snapshot of 10⁴ agents is
/// ~0.3 MB.
pub const MAX_FRAME: usize = 4 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_BLOB>()
}

/// Same encoding as [`config`] (standard, varint integers), with the frame limit.
fn frame_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_FRAME>()
}

/// Encodes any serde value.
pub fn encode<T: Serialize>(value: &T) -> Result<Vec<u8>, CodecError> {
    Ok(bincode::serde::encode_to_vec(value, config())?)
}

/// Decodes a whole blob; trailing bytes are an error (a corrupted blob must not half-decode).
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    let (v, used) = bincode::serde::decode_from_slice(bytes, config())?;
    if used != bytes.len() {
        return Err(CodecError::Trailing(bytes.len() - used));
    }
    Ok(v)
}

/// Appends the encoding of `value` to `out` (no intermediate buffer: a frame is encoded
/// straight behind its length prefix); returns the bytes appended. The caller enforces
/// [`MAX_FRAME`] (bincode limits only decoding).
pub fn encode_frame_into<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<usize, CodecError> {
    Ok(bincode::serde::encode_into_std_write(
        value,
        out,
        frame_config(),
    )?)
}

/// Decodes a whole frame body (limit [`MAX_FRAME`]); trailing bytes are an error.
pub fn decode_frame<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    let (v, used) = bincode::serde::decode_from_slice(bytes, frame_config())?;
    if used != bytes.len() {
        return Err(CodecError::Trailing(bytes.len() - used));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corruption() {
        let v: (u32, String, Vec<f64>) = (7, "ring".into(), vec![1.0, -2.5]);
        let b = encode(&v).expect("encode");
        let back: (u32, String, Vec<f64>) = decode(&b).expect("decode");
        assert_eq!(back, v);
        assert!(decode::<(u32, String, Vec<f64>)>(&b[..b.len() - 3]).is_err());
        let mut longer = b.clone();
        longer.push(0);
        assert!(decode::<(u32, String, Vec<f64>)>(&longer).is_err());
    }
}
