//! [`MapName`]: the name of a map, the namespace one deployment serves many
//! sites under (`/v1/maps/{map}/…`, gRPC's `map`, `cogctl --map`).

use std::fmt;

use serde::{Deserialize, Serialize};

/// A map's name: 1 to 59 of `[a-z0-9_-]`, starting with a letter or digit.
/// Lower case only, so that two names never meet as one file on a
/// case-insensitive disk; 59 so that `map_<name>` fits PostgreSQL's 63-byte
/// identifiers. [`MapName::DEFAULT`] is the map every route without a map
/// serves.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(value_type = String, pattern = "^[a-z0-9][a-z0-9_-]{0,58}$"))]
pub struct MapName(String);

impl MapName {
    /// The map of every route that names none (today's routes).
    pub const DEFAULT: &'static str = "default";

    /// Longest accepted name, in bytes.
    pub const MAX_LEN: usize = 59;

    /// Checks and wraps a name; `Err` says what a name may be.
    pub fn new(name: impl Into<String>) -> Result<Self, String> {
        let name = name.into();
        let ok_char =
            |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-';
        let ok_first = name
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
        if !ok_first || name.len() > Self::MAX_LEN || !name.chars().all(ok_char) {
            return Err(format!(
                "{name:?} is not a map name: 1 to {} of a-z, 0-9, _ and -, starting with a \
                 letter or digit",
                Self::MAX_LEN
            ));
        }
        Ok(Self(name))
    }

    /// The default map.
    pub fn default_map() -> Self {
        Self(Self::DEFAULT.to_owned())
    }

    /// Whether this is the default map.
    pub fn is_default(&self) -> bool {
        self.0 == Self::DEFAULT
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for MapName {
    type Error = String;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Self::new(s)
    }
}

impl From<MapName> for String {
    fn from(m: MapName) -> String {
        m.0
    }
}

impl fmt::Display for MapName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_only_the_documented_alphabet_and_length() {
        assert!(MapName::new("site-a_2").is_ok());
        assert!(MapName::new("7th").is_ok());
        assert!(MapName::new("a".repeat(59)).is_ok());
        assert!(MapName::new("a".repeat(60)).is_err());
        assert!(MapName::new("").is_err());
        assert!(MapName::new("-a").is_err());
        assert!(MapName::new("Site").is_err());
        assert!(MapName::new("a b").is_err());
        assert!(MapName::new("a/b").is_err());
        assert!(MapName::default_map().is_default());
    }
}
