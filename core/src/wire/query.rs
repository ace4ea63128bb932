//! A query request ([`QueryRequest`]) checked into the map query it asks
//! for: the rules every transport shares, and what the fuzzers drive.

use super::api::QueryRequest;
use crate::graph::RobotName;
use crate::merge::{MapQuery, ScanMode};

/// Why a query request cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct QueryError {
    /// Stable code, e.g. `embedding_dimension`.
    pub code: &'static str,
    /// The field to blame.
    pub field: &'static str,
    /// A sentence for people.
    pub message: String,
}

fn refuse(code: &'static str, field: &'static str, message: impl Into<String>) -> QueryError {
    QueryError {
        code,
        field,
        message: message.into(),
    }
}

/// The map query `q` asks for, with its embedding already in place (a text
/// query is embedded first), against features of `dim` and at most `max_k`
/// results.
pub fn map_query(q: &QueryRequest, dim: usize, max_k: usize) -> Result<MapQuery, QueryError> {
    if q.embedding.len() != dim {
        return Err(refuse(
            "embedding_dimension",
            "embedding",
            format!(
                "{} numbers, the service's features have {dim}",
                q.embedding.len()
            ),
        ));
    }
    if !q.embedding.iter().all(|x| x.is_finite()) {
        return Err(refuse("not_finite", "embedding", "NaN or infinite number"));
    }
    if q.embedding.iter().all(|&x| x == 0.0) {
        return Err(refuse("zero_feature", "embedding", "zero norm"));
    }
    if q.k == 0 || q.k > max_k {
        return Err(refuse(
            "bad_k",
            "k",
            format!("{} is not between 1 and {max_k}", q.k),
        ));
    }
    let robot = q
        .robot
        .as_deref()
        .map(RobotName::new)
        .transpose()
        .map_err(|e| refuse("bad_robot_name", "robot", e.to_string()))?;
    let near = match &q.near {
        Some(n)
            if n.center.iter().all(|x| x.is_finite())
                && n.radius.is_finite()
                && n.radius >= 0.0 =>
        {
            Some((n.center, n.radius))
        }
        Some(_) => {
            return Err(refuse(
                "bad_near",
                "near",
                "center must be finite and radius finite and not negative",
            ));
        }
        None => None,
    };
    Ok(MapQuery {
        embedding: q.embedding.clone(),
        k: q.k,
        robot,
        near,
        scan: ScanMode::default(),
        only: None,
    })
}
