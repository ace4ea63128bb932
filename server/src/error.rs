//! [`ServiceError`]: every way a request can fail, independent of transport.
//! REST maps it to an HTTP status (`rest::status_of`), gRPC to a status code
//! (`grpc::status_of`); both matches are exhaustive, so a new variant cannot
//! be forgotten by either.

use cograph_core::graph::GraphError;
use cograph_core::merge::MergeError;
use cograph_core::wire::WireError;
use cograph_core::wire::api::{ErrorBody, ErrorDetail};

/// Why the service refused or failed a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The body is not a readable delta or request (bad JSON or protobuf).
    #[error("{field}: {message}")]
    Malformed {
        /// Where.
        field: String,
        /// What.
        message: String,
    },
    /// The request is readable but not acceptable.
    #[error("{field}: {message}")]
    Invalid {
        /// Stable code, e.g. `negative_size`.
        code: &'static str,
        /// Where.
        field: String,
        /// What.
        message: String,
    },
    /// The delta does not follow the robot's history: a gap in seq, or other
    /// content under a seq already taken.
    #[error("{field}: {message}")]
    Conflict {
        /// Stable code: `seq_gap` or `seq_conflict`.
        code: &'static str,
        /// Where.
        field: String,
        /// What.
        message: String,
    },
    /// The body is larger than the configured limit.
    #[error("body: {got} bytes, more than the limit of {limit}")]
    TooLarge {
        /// Limit, bytes.
        limit: usize,
        /// Size sent (at least), bytes.
        got: usize,
    },
    /// A content type the endpoint does not take.
    #[error("content-type: {0:?} is neither application/json nor application/x-protobuf")]
    UnsupportedMedia(String),
    /// A robot, version or node that does not exist.
    #[error("{0} not found")]
    NotFound(String),
    /// No token, or one the service does not know (or revoked).
    #[error("unauthenticated: {0}")]
    Unauthenticated(String),
    /// A token that may not do this (wrong role or robot).
    #[error("forbidden: {0}")]
    Forbidden(String),
    /// The robot sends deltas faster than the configured rate.
    #[error("{robot} sends more than {per_second} deltas per second; retry in {retry_after_ms} ms")]
    RateLimited {
        /// The robot.
        robot: String,
        /// Its allowed rate.
        per_second: u32,
        /// When the next delta will be taken.
        retry_after_ms: u64,
    },
    /// The request took longer than the configured timeout.
    #[error("the request took longer than {0} ms")]
    Timeout(u64),
    /// The service cannot take this now, through no fault of the request:
    /// a retry of a delta whose first copy is still being stored, shutting
    /// down, or writes stopped because the map and the database may differ.
    /// The same request may succeed later (503 / UNAVAILABLE, `Retry-After`).
    #[error("{message}")]
    Unavailable {
        /// Stable code: `in_flight`, `shutting_down`, `retry`, `writes_stopped`,
        /// `disk_full`, `database_unavailable` or `not_writer`.
        code: &'static str,
        /// What, and what to do.
        message: String,
        /// When to try again.
        retry_after_ms: u64,
    },
    /// This deployment cannot do it (a SQLite file's job asked of the
    /// PostgreSQL store); the message says what does.
    #[error("not implemented here: {0}")]
    NotImplemented(String),
    /// The service failed (the database, most likely); nothing was changed.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// The stable code of the error.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Malformed { .. } => "malformed",
            Self::Invalid { code, .. }
            | Self::Conflict { code, .. }
            | Self::Unavailable { code, .. } => code,
            Self::TooLarge { .. } => "too_large",
            Self::UnsupportedMedia(_) => "unsupported_media_type",
            Self::NotFound(_) => "not_found",
            Self::Unauthenticated(_) => "unauthenticated",
            Self::Forbidden(_) => "forbidden",
            Self::RateLimited { .. } => "rate_limited",
            Self::Timeout(_) => "timeout",
            Self::NotImplemented(_) => "not_implemented",
            Self::Internal(_) => "internal",
        }
    }

    /// The field to blame, if any.
    pub fn field(&self) -> Option<String> {
        match self {
            Self::Malformed { field, .. }
            | Self::Invalid { field, .. }
            | Self::Conflict { field, .. } => Some(field.clone()),
            Self::TooLarge { .. } => Some("body".into()),
            Self::UnsupportedMedia(_) => Some("content-type".into()),
            Self::NotFound(_)
            | Self::Unauthenticated(_)
            | Self::Forbidden(_)
            | Self::RateLimited { .. }
            | Self::Timeout(_)
            | Self::Unavailable { .. }
            | Self::NotImplemented(_)
            | Self::Internal(_) => None,
        }
    }

    /// The JSON error body.
    pub fn body(&self) -> ErrorBody {
        ErrorBody {
            error: ErrorDetail {
                code: self.code().into(),
                field: self.field(),
                message: self.to_string(),
            },
        }
    }

    /// How long the client should wait before sending the request again,
    /// for the errors that say so (429 and 503, with `Retry-After`).
    pub fn retry_after_ms(&self) -> Option<u64> {
        match self {
            Self::RateLimited { retry_after_ms, .. } | Self::Unavailable { retry_after_ms, .. } => {
                Some(*retry_after_ms)
            }
            _ => None,
        }
    }

    /// `Retry-After` in whole seconds, rounded up so that a retry then fits.
    pub fn retry_after_seconds(&self) -> Option<u64> {
        self.retry_after_ms().map(|ms| ms.div_ceil(1000).max(1))
    }

    /// A transient [`Self::Unavailable`].
    pub fn unavailable(
        code: &'static str,
        message: impl Into<String>,
        retry_after_ms: u64,
    ) -> Self {
        Self::Unavailable {
            code,
            message: message.into(),
            retry_after_ms,
        }
    }

    /// Writes to the log at the level the error deserves: a server failure
    /// at ERROR, a transient refusal at WARN, a client's mistake not at all
    /// (the metrics count those).
    pub fn log(&self) {
        match self {
            Self::Internal(m) => tracing::error!("{m}"),
            Self::Unavailable { code, message, .. } => tracing::warn!(code, "{message}"),
            _ => {}
        }
    }

    /// An `Invalid` error for `field`.
    pub fn invalid(
        code: &'static str,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            code,
            field: field.into(),
            message: message.into(),
        }
    }
}

// Messages of the core errors already start with "field: "; keep the reason only.
fn reason(message: String, field: &str) -> String {
    message
        .strip_prefix(&format!("{field}: "))
        .map(str::to_owned)
        .unwrap_or(message)
}

impl From<cograph_core::wire::QueryError> for ServiceError {
    fn from(e: cograph_core::wire::QueryError) -> Self {
        Self::Invalid {
            code: e.code,
            field: e.field.into(),
            message: e.message,
        }
    }
}

impl From<GraphError> for ServiceError {
    fn from(e: GraphError) -> Self {
        let field = e.field();
        if let GraphError::BadSeq { .. } = e {
            return Self::Conflict {
                code: e.code(),
                message: reason(e.to_string(), &field),
                field,
            };
        }
        Self::Invalid {
            code: e.code(),
            message: reason(e.to_string(), &field),
            field,
        }
    }
}

impl From<WireError> for ServiceError {
    fn from(e: WireError) -> Self {
        match e {
            WireError::Graph(g) => g.into(),
            WireError::Protobuf(p) => Self::Malformed {
                field: "body".into(),
                message: format!("not a cograph.v1.GraphDelta: {p}"),
            },
            other => {
                let field = other.field();
                Self::Invalid {
                    code: other.code(),
                    message: reason(other.to_string(), &field),
                    field,
                }
            }
        }
    }
}

impl From<cograph_core::wire::AcceptError> for ServiceError {
    fn from(e: cograph_core::wire::AcceptError) -> Self {
        use cograph_core::wire::AcceptError;
        match e {
            AcceptError::TooLarge { limit, got } => Self::TooLarge { limit, got },
            AcceptError::Malformed(message) => Self::Malformed {
                field: "body".into(),
                message,
            },
            AcceptError::Wire(w) => w.into(),
            AcceptError::Graph(g) => g.into(),
            AcceptError::Invalid {
                code,
                field,
                message,
            } => Self::Invalid {
                code,
                field: field.into(),
                message,
            },
        }
    }
}

impl From<MergeError> for ServiceError {
    fn from(e: MergeError) -> Self {
        match e {
            MergeError::Graph(g) => g.into(),
            MergeError::Coded(id) => Self::Internal(format!("node {id} reached the merge coded")),
        }
    }
}

/// When to ask again a database that was out of reach (a PostgreSQL server
/// restarting, a connection lost).
const DATABASE_RETRY_MS: u64 = 1000;

impl From<crate::store::StoreError> for ServiceError {
    fn from(e: crate::store::StoreError) -> Self {
        if e.is_disk_full() {
            return crate::service::disk_full_error(&e.to_string());
        }
        if e.is_transient() {
            return Self::unavailable(
                "database_unavailable",
                format!("the database is out of reach for now ({e}); send it again"),
                DATABASE_RETRY_MS,
            );
        }
        match e {
            crate::store::StoreError::Unsupported(why) => Self::NotImplemented(why.into()),
            crate::store::StoreError::Fenced(why) => Self::unavailable(
                "not_writer",
                format!("not stored: {why}; send it to the writer, or here again shortly"),
                DATABASE_RETRY_MS,
            ),
            e => Self::Internal(e.to_string()),
        }
    }
}
