//! Access: tokens with a role, checked by [`MapService::authorize`] for
//! every request when auth is on.
//!
//! - `robot`: uploads its own robot's deltas (no other robot's), and reads.
//! - `operator`: reads and queries.
//! - `admin`: everything, and makes and revokes tokens.
//!
//! A token is `cg_<id>_<secret>`: 8 hex digits of public id and 64 of secret
//! from the OS-seeded CSPRNG. The database keeps its SHA-256 only.

use cograph_core::graph::RobotName;
use cograph_core::wire::MapName;
pub use cograph_core::wire::api::Role;
use cograph_core::wire::api::{TokenCreated, TokenList, TokenRequest};
use rand::RngCore;
use sha2::{Digest, Sha256};

use crate::error::ServiceError;
use crate::service::MapService;
use crate::store::Store;

/// What a request wants to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action<'a> {
    /// Upload a delta of this robot.
    Upload(&'a str),
    /// Read robots, graphs, the map, the change feed, metrics; query.
    Read,
    /// Make, list or revoke tokens.
    Admin,
    /// Copy the whole database (`GET /v1/backup`): an admin's with auth on;
    /// with auth off anyone's who may read and write (loopback).
    Backup,
    /// Make a map (`PUT /v1/maps/{map}`): an admin's with auth on; with
    /// auth off anyone's who may read and write (loopback).
    MakeMap,
}

/// Who a token belongs to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Principal {
    /// The token's public id.
    pub token_id: String,
    /// Its role.
    pub role: Role,
    /// For a robot token, its robot.
    pub robot: Option<String>,
    /// The maps it may act on; empty: every map.
    pub maps: Vec<MapName>,
}

impl Principal {
    /// Whether the principal may do `action` on map `map` (None: the
    /// deployment's own business, tokens and the list of maps); `Err` says
    /// why not (403).
    pub fn allows(&self, map: Option<&MapName>, action: Action<'_>) -> Result<(), String> {
        match map {
            _ if self.maps.is_empty() => {}
            Some(m) if self.maps.contains(m) => {}
            Some(m) => {
                return Err(format!(
                    "token {} acts on the maps {}, not {m}",
                    self.token_id,
                    self.maps_said()
                ));
            }
            None if action == Action::Read => {}
            None => {
                return Err(format!(
                    "token {} is limited to the maps {}: only a token of every map manages \
                     tokens and maps",
                    self.token_id,
                    self.maps_said()
                ));
            }
        }
        match (self.role, action) {
            (Role::Admin, _) | (_, Action::Read) => Ok(()),
            (Role::Robot, Action::Upload(r)) if self.robot.as_deref() == Some(r) => Ok(()),
            (Role::Robot, Action::Upload(r)) => Err(format!(
                "token {} uploads for {}, not {r}",
                self.token_id,
                self.robot.as_deref().unwrap_or("?")
            )),
            (role, Action::Upload(_)) => Err(format!("a {role} token cannot upload deltas")),
            (role, Action::Admin) => Err(format!("a {role} token cannot manage tokens")),
            (role, Action::Backup) => Err(format!("a {role} token cannot take backups")),
            (role, Action::MakeMap) => Err(format!("a {role} token cannot make maps")),
        }
    }
}

impl Principal {
    fn maps_said(&self) -> String {
        self.maps
            .iter()
            .map(MapName::as_str)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The token of an `Authorization` header value (`Bearer TOKEN`), for both
/// transports.
pub fn bearer(header: &str) -> Option<&str> {
    header
        .strip_prefix("Bearer ")
        .or_else(|| header.strip_prefix("bearer "))
        .map(str::trim)
}

/// A new token: the secret, shown once, and what is stored of it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IssuedToken {
    /// Public id.
    pub id: String,
    /// The whole token, `cg_<id>_<secret>`.
    pub token: String,
    /// Its SHA-256, hex.
    pub hash: String,
}

/// Makes a token.
pub fn issue() -> IssuedToken {
    let mut rng = rand::rng();
    let mut id = [0u8; 4];
    let mut secret = [0u8; 32];
    rng.fill_bytes(&mut id);
    rng.fill_bytes(&mut secret);
    let id = hex(&id);
    let token = format!("cg_{id}_{}", hex(&secret));
    let hash = hash(&token);
    IssuedToken { id, token, hash }
}

/// The SHA-256 of a token, hex: what the database holds.
pub fn hash(token: &str) -> String {
    hex(&Sha256::digest(token.as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Makes a token in `store` (the service's route, and `cogctl token create
/// --db` for the first admin token, go through here).
pub async fn create_token(store: &Store, req: TokenRequest) -> Result<TokenCreated, ServiceError> {
    let robot = match (req.role, &req.robot) {
        (Role::Robot, Some(r)) => Some(RobotName::new(r.as_str())?.to_string()),
        (Role::Robot, None) => {
            return Err(ServiceError::invalid(
                "missing_robot",
                "robot",
                "a robot token names its robot",
            ));
        }
        (_, Some(_)) => {
            return Err(ServiceError::invalid(
                "unexpected_robot",
                "robot",
                "only robot tokens name a robot",
            ));
        }
        (_, None) => None,
    };
    let mut maps = req.maps.clone();
    maps.sort();
    maps.dedup();
    for m in &maps {
        if !m.is_default() && store.find_map(m).await?.is_none() {
            return Err(ServiceError::invalid(
                "unknown_map",
                "maps",
                format!("no map {m}: make it first (PUT /v1/maps/{m})"),
            ));
        }
    }
    let issued = issue();
    let info = store
        .create_token(&issued, req.role, robot.as_deref(), &req.label, &maps)
        .await?;
    tracing::info!(id = %info.id, role = %info.role, "token created");
    Ok(TokenCreated {
        token: issued.token,
        info,
    })
}

/// How the service is exposed, as [`check_exposure`] decided.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Exposure {
    /// Tokens are checked.
    Guarded,
    /// No tokens, on loopback only: anyone on this machine may read and write.
    OpenOnLoopback,
    /// No tokens on a network address, as asked with `--insecure`.
    OpenOnNetwork,
}

/// The secure default: without auth the service serves loopback only,
/// unless `insecure` says otherwise; `Err` is why it must not start.
pub fn check_exposure(
    addrs: &[std::net::SocketAddr],
    auth: bool,
    insecure: bool,
) -> Result<Exposure, String> {
    if auth {
        return Ok(Exposure::Guarded);
    }
    let exposed: Vec<String> = addrs
        .iter()
        .filter(|a| !a.ip().is_loopback())
        .map(ToString::to_string)
        .collect();
    match (exposed.is_empty(), insecure) {
        (true, _) => Ok(Exposure::OpenOnLoopback),
        (false, true) => Ok(Exposure::OpenOnNetwork),
        (false, false) => Err(format!(
            "refusing to serve {} without auth: pass --auth (and make tokens with \
             `cogctl token create --db DB --role admin`), or --insecure to serve it open",
            exposed.join(" and ")
        )),
    }
}

impl MapService {
    /// Checks that `token` (the bearer token the request carried) may do
    /// `action` on this map: 401 for no, unknown or revoked token, 403 for
    /// a token of the wrong role, robot or maps. Everything but managing
    /// tokens is allowed when auth is off.
    pub async fn authorize(
        &self,
        token: Option<&str>,
        action: Action<'_>,
    ) -> Result<(), ServiceError> {
        self.authorize_on(Some(self.map_name()), token, action)
            .await
    }

    /// [`Self::authorize`] for the deployment's own business (tokens, the
    /// list of maps), which a token limited to maps may only read.
    pub async fn authorize_deployment(
        &self,
        token: Option<&str>,
        action: Action<'_>,
    ) -> Result<(), ServiceError> {
        self.authorize_on(None, token, action).await
    }

    async fn authorize_on(
        &self,
        map: Option<&MapName>,
        token: Option<&str>,
        action: Action<'_>,
    ) -> Result<(), ServiceError> {
        if !self.config().auth {
            // Tokens are made only by an admin token (auth on) or on the
            // host (`cogctl token create --db`): a token minted by an
            // anonymous request would let anyone who could reach the open
            // service in once it turns auth on.
            if action == Action::Admin {
                return Err(ServiceError::Forbidden(
                    "auth is off, so no request is an admin's: tokens are managed with an \
                     admin token on a server started with --auth, or with \
                     `cogctl token create --db DB` on the host"
                        .into(),
                ));
            }
            return Ok(());
        }
        let token = token.ok_or_else(|| {
            ServiceError::Unauthenticated("no token: send `Authorization: Bearer TOKEN`".into())
        })?;
        let principal = self
            .home()
            .find_token(&hash(token))
            .await?
            .ok_or_else(|| ServiceError::Unauthenticated("unknown or revoked token".into()))?;
        principal
            .allows(map, action)
            .map_err(ServiceError::Forbidden)
    }
}

impl MapService {
    /// `POST /v1/tokens`: makes a token; its secret is in the answer only.
    pub async fn create_token(&self, req: TokenRequest) -> Result<TokenCreated, ServiceError> {
        create_token(self.home(), req).await
    }

    /// Whether a live admin token exists.
    pub async fn has_admin_token(&self) -> Result<bool, ServiceError> {
        Ok(self.home().has_admin_token().await?)
    }

    /// `GET /v1/tokens`: every token, without secrets.
    pub async fn list_tokens(&self) -> Result<TokenList, ServiceError> {
        Ok(TokenList {
            tokens: self.home().list_tokens().await?,
        })
    }

    /// `DELETE /v1/tokens/{id}`: revokes a token from now on; the change
    /// feeds it opened end at once ([`Self::changes_for`]).
    pub async fn revoke_token(&self, id: &str) -> Result<(), ServiceError> {
        if self.home().revoke_token(id).await? {
            tracing::info!(id, "token revoked");
            self.tokens_changed();
            Ok(())
        } else {
            Err(ServiceError::NotFound(format!("live token {id:?}")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn principal(role: Role, robot: Option<&str>) -> Principal {
        Principal {
            token_id: "0000abcd".into(),
            role,
            robot: robot.map(Into::into),
            maps: Vec::new(),
        }
    }

    #[test]
    fn roles_allow_what_they_say() {
        let robot = principal(Role::Robot, Some("robot_a"));
        assert!(robot.allows(None, Action::Upload("robot_a")).is_ok());
        assert!(robot.allows(None, Action::Upload("robot_b")).is_err());
        assert!(robot.allows(None, Action::Read).is_ok());
        assert!(robot.allows(None, Action::Admin).is_err());
        let operator = principal(Role::Operator, None);
        assert!(operator.allows(None, Action::Read).is_ok());
        assert!(operator.allows(None, Action::Upload("robot_a")).is_err());
        assert!(operator.allows(None, Action::Admin).is_err());
        let admin = principal(Role::Admin, None);
        assert!(admin.allows(None, Action::Upload("robot_a")).is_ok());
        assert!(admin.allows(None, Action::Admin).is_ok());
    }

    #[test]
    fn a_token_limited_to_maps_acts_only_there() {
        let a = MapName::new("site-a").unwrap();
        let b = MapName::new("site-b").unwrap();
        let admin = Principal {
            maps: vec![a.clone()],
            ..principal(Role::Admin, None)
        };
        assert!(admin.allows(Some(&a), Action::Upload("robot_a")).is_ok());
        assert!(admin.allows(Some(&a), Action::Backup).is_ok());
        let other = admin.allows(Some(&b), Action::Read).unwrap_err();
        assert!(
            other.contains("site-a") && other.contains("site-b"),
            "{other}"
        );
        // The deployment's business: it may read the list of maps, not
        // manage tokens or make maps.
        assert!(admin.allows(None, Action::Read).is_ok());
        assert!(admin.allows(None, Action::Admin).is_err());
        assert!(admin.allows(None, Action::MakeMap).is_err());
        // A token of every map acts on any.
        let every = principal(Role::Operator, None);
        assert!(every.allows(Some(&b), Action::Read).is_ok());
        assert!(every.allows(Some(&b), Action::MakeMap).is_err());
    }

    #[test]
    fn without_auth_only_loopback_serves_unless_told_insecure() {
        let local: std::net::SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let local6: std::net::SocketAddr = "[::1]:50051".parse().unwrap();
        let any: std::net::SocketAddr = "0.0.0.0:8080".parse().unwrap();
        assert_eq!(
            check_exposure(&[local, local6], false, false),
            Ok(Exposure::OpenOnLoopback)
        );
        let refused = check_exposure(&[local, any], false, false).unwrap_err();
        assert!(refused.contains("0.0.0.0:8080") && refused.contains("--auth"));
        assert_eq!(
            check_exposure(&[any], false, true),
            Ok(Exposure::OpenOnNetwork)
        );
        assert_eq!(check_exposure(&[any], true, false), Ok(Exposure::Guarded));
    }

    #[test]
    fn tokens_are_unique_and_only_their_hash_matches() {
        let a = issue();
        let b = issue();
        assert_ne!(a.token, b.token);
        assert!(a.token.starts_with(&format!("cg_{}_", a.id)));
        assert_eq!(a.token.len(), 3 + 8 + 1 + 64);
        assert_eq!(hash(&a.token), a.hash);
        assert_ne!(hash(&b.token), a.hash);
    }
}
