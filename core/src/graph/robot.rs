use std::fmt;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::GraphError;

/// A robot's name: 1 to 64 of `[A-Za-z0-9_-]`, so it is safe in URLs, file
/// names and log lines without escaping.
///
/// Held as one shared `Arc<str>`: every global node's member names its
/// robot, and a clone is a count, not a copy of the text.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(value_type = String, pattern = "^[A-Za-z0-9_-]{1,64}$"))]
pub struct RobotName(Arc<str>);

impl RobotName {
    /// Longest accepted name, in bytes.
    pub const MAX_LEN: usize = 64;

    /// Checks and wraps a name.
    pub fn new(name: impl Into<String>) -> Result<Self, GraphError> {
        let name = name.into();
        let ok_char = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if name.is_empty() || name.len() > Self::MAX_LEN || !name.chars().all(ok_char) {
            return Err(GraphError::BadRobotName(name));
        }
        Ok(Self(name.into()))
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for RobotName {
    type Error = GraphError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Self::new(s)
    }
}

impl From<RobotName> for String {
    fn from(r: RobotName) -> String {
        r.0.to_string()
    }
}

impl fmt::Display for RobotName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_only_the_documented_alphabet_and_length() {
        assert!(RobotName::new("robot_A-1").is_ok());
        assert!(RobotName::new("a".repeat(64)).is_ok());
        assert!(RobotName::new("a".repeat(65)).is_err());
        assert!(RobotName::new("").is_err());
        assert!(RobotName::new("has space").is_err());
        assert!(RobotName::new("ünï").is_err());
    }
}
