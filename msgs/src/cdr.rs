//! CDR (little-endian, XCDR1 "plain CDR") encoding of whole DDS payloads, as stored in rosbag2
//! MCAP files: a 4-byte encapsulation header followed by the CDR body.
//!
//! Uses RustDDS's own `cdr_encoding` through the `ros2_client` re-export, so it is exactly what
//! the DDS writer puts on the wire.

use byteorder::{BigEndian, LittleEndian};
use ros2_client::dds::rustdds::cdr_encoding;
use serde::{de::DeserializeOwned, Serialize};

/// Encapsulation header for CDR little endian (`CDR_LE`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header for CDR big endian (`CDR_BE`).
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why a payload could not be encoded or decoded.
#[derive(Debug)]
pub enum CdrError {
    /// Shorter than the 4-byte encapsulation header.
    TooShort(usize),
    /// An encapsulation other than plain CDR (e.g. XCDR2).
    UnsupportedEncapsulation([u8; 2]),
    /// The serialiser or deserialiser failed.
    Codec(String),
}

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CdrError::TooShort(n) => write!(
                f,
                "CDR payload of {n} bytes is shorter than its 4-byte header"
            ),
            CdrError::UnsupportedEncapsulation(e) => {
                write!(
                    f,
                    "unsupported encapsulation {:02x} {:02x} (only plain CDR BE/LE)",
                    e[0], e[1]
                )
            }
            CdrError::Codec(e) => write!(f, "CDR codec: {e}"),
        }
    }
}

impl std::error::Error for CdrError {}

/// Serialise `msg` as a full little-endian payload (header + body).
pub fn to_payload<M: Serialize>(msg: &M) -> Result<Vec<u8>, CdrError> {
    let body =
        cdr_encoding::to_vec::<M, LittleEndian>(msg).map_err(|e| CdrError::Codec(e.to_string()))?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Deserialise a full payload (header + body), little or big endian.
pub fn from_payload<M: DeserializeOwned>(payload: &[u8]) -> Result<M, CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::TooShort(payload.len()));
    }
    let body = &payload[4..];
    let res = match [payload[0], payload[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<M, BigEndian>(body),
        other => return Err(CdrError::UnsupportedEncapsulation(other)),
    };
    res.map(|(m, _consumed)| m)
        .map_err(|e| CdrError::Codec(e.to_string()))
}
