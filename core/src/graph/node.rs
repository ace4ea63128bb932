use std::borrow::Cow;
use std::sync::Arc;

use serde::{Deserialize, Serialize, Serializer};

use super::GraphError;

/// A node's id, unique within its robot.
pub type NodeId = u32;

/// Longest accepted label, in bytes.
pub const MAX_LABEL_BYTES: usize = 128;

/// A node's semantic feature as it travels.
///
/// Its JSON form (what a delta's content hash is taken over) writes a
/// [`Feature::Quantized`] as the `dense` floats it stands for, so the hash
/// of a delta does not depend on which of the two a raw feature is held as.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The full D-dim feature, as floats (as JSON and the robot side hold it).
    Dense(Vec<f32>),
    /// A code made by the delta's codec: k components quantized to int8
    /// (value = byte / 127).
    Code(Vec<i8>),
    /// The full D-dim feature as the wire's raw block carries it, kept so: a
    /// quarter of the floats' size, and no loss (the floats are a function
    /// of these bytes).
    Quantized(QuantizedFeature),
}

/// A raw feature as the wire carries it: D int8 values and one scale, and
/// the norm it has been divided by since (1 as it came).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QuantizedFeature {
    /// value = byte / 127 × scale / norm.
    pub scale: f32,
    /// What the values are divided by: 1 off the wire, the norm once
    /// normalised ([`Feature::normalize`]).
    pub norm: f32,
    /// One byte per dimension; shared (not copied) by the query row of a
    /// global node that is this node alone.
    #[serde(with = "crate::saved::i8s")]
    pub bytes: Arc<[i8]>,
}

impl QuantizedFeature {
    /// The feature of `bytes` and `scale` as the wire's raw block carries them.
    pub fn from_wire(scale: f32, bytes: Vec<i8>) -> Self {
        Self {
            scale,
            norm: 1.0,
            bytes: bytes.into(),
        }
    }

    /// The floats it stands for (the one rule, on ingest and replay alike):
    /// the very floats a division of the wire's floats by `norm` gives.
    pub fn values(&self) -> Vec<f32> {
        Self::values_of(&self.bytes, self.scale, self.norm)
    }

    /// The floats of `bytes` under `scale` and `norm`: [`Self::values`]
    /// for a feature held as its parts (the query rows hold a raw feature
    /// so, [`crate::merge::QueryIndex`]).
    pub fn values_of(bytes: &[i8], scale: f32, norm: f32) -> Vec<f32> {
        bytes
            .iter()
            .map(|&b| b as f32 / 127.0 * scale / norm)
            .collect()
    }
}

impl Feature {
    /// The code, when the feature travels as one.
    pub fn code(&self) -> Option<&[i8]> {
        match self {
            Feature::Code(c) => Some(c),
            Feature::Dense(_) | Feature::Quantized(_) => None,
        }
    }

    /// The full feature as floats (borrowed when held so); None for a code.
    pub fn dense(&self) -> Option<Cow<'_, [f32]>> {
        match self {
            Feature::Dense(f) => Some(Cow::Borrowed(f)),
            Feature::Quantized(q) => Some(Cow::Owned(q.values())),
            Feature::Code(_) => None,
        }
    }

    /// Scales a full feature to unit norm, bit for bit as
    /// [`crate::vector::normalize`] scales its floats; a quantized feature
    /// keeps its bytes (and notes the norm) the first time.
    pub fn normalize(&mut self) {
        match self {
            Feature::Dense(f) => crate::vector::normalize(f),
            Feature::Quantized(q) if q.norm == 1.0 => {
                let n = crate::vector::norm(&q.values());
                if n > 0.0 {
                    q.norm = n;
                }
            }
            Feature::Quantized(q) => {
                let mut f = q.values();
                crate::vector::normalize(&mut f);
                *self = Feature::Dense(f);
            }
            Feature::Code(_) => {}
        }
    }

    /// The full feature's dimension; None for a code.
    pub fn dense_len(&self) -> Option<usize> {
        match self {
            Feature::Dense(f) => Some(f.len()),
            Feature::Quantized(q) => Some(q.bytes.len()),
            Feature::Code(_) => None,
        }
    }
}

impl Serialize for Feature {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Feature::Dense(f) => s.serialize_newtype_variant("Feature", 0, "dense", f),
            Feature::Code(c) => s.serialize_newtype_variant("Feature", 1, "code", c),
            Feature::Quantized(q) if s.is_human_readable() => {
                s.serialize_newtype_variant("Feature", 0, "dense", &q.values())
            }
            Feature::Quantized(q) => s.serialize_newtype_variant("Feature", 2, "quantized", q),
        }
    }
}

/// An object node of a COGraph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Unique within the robot.
    pub id: NodeId,
    /// Centre of the object in metres, in the robot's local frame.
    pub position: [f32; 3],
    /// Axis-aligned bounding-box size in metres.
    pub size: [f32; 3],
    /// The segmenter's class.
    pub label: String,
    /// The semantic feature, dense or coded.
    pub feature: Feature,
}

impl Node {
    /// Checks what can be checked of a node alone: finite numbers, a
    /// non-negative size, a label of at most [`MAX_LABEL_BYTES`], and a dense
    /// feature of dimension `dim` with non-zero norm (`dim` = None skips the
    /// dimension check).
    pub fn validate(&self, dim: Option<usize>) -> Result<(), GraphError> {
        let id = self.id;
        let field = |f: &'static str| move || GraphError::NotFinite { node: id, field: f };
        if !self.position.iter().all(|x| x.is_finite()) {
            return Err(field("position")());
        }
        if !self.size.iter().all(|x| x.is_finite()) {
            return Err(field("size")());
        }
        if self.size.iter().any(|&s| s < 0.0) {
            return Err(GraphError::NegativeSize(id));
        }
        if self.label.len() > MAX_LABEL_BYTES {
            return Err(GraphError::LabelTooLong {
                node: id,
                len: self.label.len(),
            });
        }
        if let Some(f) = self.feature.dense() {
            if let Some(dim) = dim
                && f.len() != dim
            {
                return Err(GraphError::FeatureDimension {
                    node: id,
                    expected: dim,
                    got: f.len(),
                });
            }
            if !f.iter().all(|x| x.is_finite()) {
                return Err(field("feature")());
            }
            if f.iter().all(|&x| x == 0.0) {
                return Err(GraphError::ZeroFeature(id));
            }
        }
        Ok(())
    }
}
