//! The one codec module: bincode 2 with serde, a fixed configuration and a size limit, so
//! every blob on the wire (the mission parameters) is encoded and decoded the same way.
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

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_BLOB>()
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
