use serde::{Deserialize, Serialize};

use super::GraphError;

/// A node's id, unique within its robot.
pub type NodeId = u32;

/// Longest accepted label, in bytes.
pub const MAX_LABEL_BYTES: usize = 128;

/// A node's semantic feature as it travels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The full D-dim feature (after the wire's 8-bit quantization when it came off the wire).
    Dense(Vec<f32>),
    /// A code made by the delta's codec: k components quantized to int8
    /// (value = byte / 127).
    Code(Vec<i8>),
}

impl Feature {
    /// The code, when the feature travels as one.
    pub fn code(&self) -> Option<&[i8]> {
        match self {
            Feature::Code(c) => Some(c),
            Feature::Dense(_) => None,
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
        if let Feature::Dense(f) = &self.feature {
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
