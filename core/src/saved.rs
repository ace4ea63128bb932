//! The saved form's helpers (`TeamMap::save`): long runs of numbers as one
//! run of little-endian bytes, so saving and loading a large map copies
//! memory instead of making a call per number.

use serde::de::{Error, Visitor};
use serde::{Deserializer, Serializer};

// Reads a run of bytes in whatever form the format hands it over.
struct Bytes<T>(fn(&[u8]) -> Option<T>);

impl<T> Visitor<'_> for Bytes<T> {
    type Value = T;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a run of little-endian numbers")
    }

    fn visit_bytes<E: Error>(self, v: &[u8]) -> Result<T, E> {
        (self.0)(v).ok_or_else(|| E::custom("a run of numbers cut short"))
    }

    fn visit_byte_buf<E: Error>(self, v: Vec<u8>) -> Result<T, E> {
        self.visit_bytes(&v)
    }
}

/// `#[serde(with)]` for `Vec<f32>`.
pub(crate) mod f32s {
    use super::*;

    /// Writes the floats as their little-endian bytes.
    pub fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        #[cfg(target_endian = "little")]
        return s.serialize_bytes(bytemuck::cast_slice(v));
        #[cfg(not(target_endian = "little"))]
        return s.serialize_bytes(&v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>());
    }

    /// Reads what [`serialize`] wrote.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        d.deserialize_bytes(Bytes(from_bytes))
    }

    /// The floats of `b` (None unless whole floats).
    pub fn from_bytes(b: &[u8]) -> Option<Vec<f32>> {
        if !b.len().is_multiple_of(4) {
            return None;
        }
        // One copy of the bytes (they need not be aligned): a large map's
        // load spent a third of its time in the float-by-float loop.
        #[cfg(target_endian = "little")]
        return Some(bytemuck::pod_collect_to_vec(b));
        #[cfg(not(target_endian = "little"))]
        return Some(
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        );
    }
}

/// `#[serde(with)]` for `Vec<i8>` and `Arc<[i8]>`.
pub(crate) mod i8s {
    use super::*;

    /// Writes the bytes as they are.
    pub fn serialize<S: Serializer>(v: &[i8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(bytemuck::cast_slice(v))
    }

    /// Reads what [`serialize`] wrote.
    pub fn deserialize<'de, D: Deserializer<'de>, T: From<Vec<i8>>>(d: D) -> Result<T, D::Error> {
        let v: Vec<i8> =
            d.deserialize_bytes(Bytes(|b| Some(bytemuck::cast_slice::<u8, i8>(b).to_vec())))?;
        Ok(v.into())
    }
}
