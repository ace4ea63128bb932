//! Many maps per deployment. A map is a namespace with its own team map,
//! reference robot, thresholds, writer and database (a SQLite file in the
//! folder beside the default map's, or a schema of the PostgreSQL
//! database: [`Store::open_map`]). The default map is the service `run`
//! serves; it holds the deployment's own tables (tokens, the list of maps)
//! and the [`Maps`] of every other, each a [`MapService`] of its own.
//!
//! A map besides `default` is made by `PUT /v1/maps/{map}` (listed in the
//! default map's `maps` table), opened at start when listed, and opened on
//! first use when another instance listed it since: on PostgreSQL, the
//! instance that opens a map takes its writer's lease or follows it.

use std::collections::BTreeMap;
use std::sync::Arc;

use cograph_core::merge::MergeConfig;
use cograph_core::wire::MapName;
use cograph_core::wire::api::{MapInfo, MapList, MapRequest};

use super::{MapService, StartError};
use crate::error::ServiceError;
use crate::store::{Store, StoredMap};
use crate::text::TextEncoder;

/// What every map of one deployment shares.
pub(super) struct Deployment {
    /// The default map's database: the tokens, and the list of maps.
    pub(super) home: Store,
    /// Bumped when a token is revoked, so that every map's feeds it
    /// opened end.
    pub(super) tokens: tokio::sync::watch::Sender<u64>,
    /// The text model, loaded once for every map.
    pub(super) text: Option<Arc<TextEncoder>>,
    /// The codecs, loaded once for every map.
    pub(super) codecs: Arc<super::CodecRegistry>,
}

/// The maps besides `default`, open on this instance.
pub(super) struct Maps {
    // None once the deployment closes: no map opens after.
    open: std::sync::Mutex<Option<BTreeMap<MapName, MapService>>>,
    // Held while a map opens, so that two requests open it once.
    opening: tokio::sync::Mutex<()>,
}

impl Maps {
    pub(super) fn new() -> Self {
        Self {
            open: std::sync::Mutex::new(Some(BTreeMap::new())),
            opening: tokio::sync::Mutex::new(()),
        }
    }

    // The open map `name`; Err once the deployment closes.
    fn get(&self, name: &MapName) -> Result<Option<MapService>, ServiceError> {
        let open = self
            .open
            .lock()
            .map_err(|_| ServiceError::Internal("the maps' lock was poisoned".into()))?;
        match open.as_ref() {
            Some(o) => Ok(o.get(name).cloned()),
            None => Err(super::ingest::shutting_down()),
        }
    }

    // Every open map.
    fn all(&self) -> Vec<MapService> {
        self.open
            .lock()
            .ok()
            .and_then(|o| o.as_ref().map(|o| o.values().cloned().collect()))
            .unwrap_or_default()
    }
}

// A map name from a request.
fn map_name(map: &str) -> Result<MapName, ServiceError> {
    MapName::new(map).map_err(|why| ServiceError::invalid("bad_map", "map", why))
}

// The thresholds a map was listed with.
fn thresholds(stored: &StoredMap) -> Result<MergeConfig, ServiceError> {
    serde_json::from_str(&stored.thresholds)
        .map_err(|e| ServiceError::Internal(format!("map {}: stored thresholds: {e}", stored.name)))
}

impl MapService {
    /// This map's name.
    pub fn map_name(&self) -> &MapName {
        &self.inner.name
    }

    // The other maps, on the default map's service.
    fn maps(&self) -> Result<&Maps, ServiceError> {
        self.inner.maps.as_ref().ok_or_else(|| {
            ServiceError::Internal(format!("map {} asked for another map", self.inner.name))
        })
    }

    /// The service of map `map` (`default`: this one), opened here when it
    /// is listed and not open yet; 404 when no map has that name.
    pub async fn map_named(&self, map: &str) -> Result<MapService, ServiceError> {
        let name = map_name(map)?;
        if name == self.inner.name {
            return Ok(self.clone());
        }
        let maps = self.maps()?;
        if let Some(s) = maps.get(&name)? {
            return Ok(s);
        }
        let _opening = maps.opening.lock().await;
        if let Some(s) = maps.get(&name)? {
            return Ok(s);
        }
        let stored = self
            .inner
            .deployment
            .home
            .find_map(&name)
            .await?
            .ok_or_else(|| {
                ServiceError::NotFound(format!("map {name} (make it with PUT /v1/maps/{name})"))
            })?;
        let service = self.open_map(&stored).await?;
        let kept = maps.open.lock().ok().and_then(|mut o| {
            o.as_mut()
                .map(|o| o.insert(name.clone(), service.clone()))
                .map(|_| ())
        });
        if kept.is_none() {
            // The deployment closed meanwhile.
            service.close().await;
            return Err(super::ingest::shutting_down());
        }
        Ok(service)
    }

    // Opens a listed map's service over its own database.
    async fn open_map(&self, stored: &StoredMap) -> Result<MapService, ServiceError> {
        let config = crate::ServiceConfig {
            merge: thresholds(stored)?,
            ..self.inner.config.clone()
        };
        let store = Store::open_map(
            self.store().location(),
            &stored.name,
            config.durability,
            config.max_db_mb,
        )
        .await?;
        tracing::info!(map = %stored.name, "map opened");
        MapService::start(
            stored.name.clone(),
            config,
            store,
            self.inner.deployment.clone(),
            None,
        )
        .await
        .map_err(|e| match e {
            StartError::Store(e) => e.into(),
            e => ServiceError::Internal(format!("opening map {}: {e}", stored.name)),
        })
    }

    /// Opens every listed map (at start): each takes its writer's lease or
    /// follows it, and catches up with its database.
    pub(super) async fn open_listed_maps(&self) -> Result<(), StartError> {
        for stored in self.inner.deployment.home.list_maps().await? {
            self.map_named(stored.name.as_str())
                .await
                .map_err(|e| StartError::Config(format!("map {}: {e}", stored.name)))?;
        }
        Ok(())
    }

    /// `PUT /v1/maps/{map}`: lists map `map` with `req`'s thresholds (the
    /// server's by default) and opens it; the same request again answers
    /// the map as it is. 409 when it exists with other thresholds, which a
    /// map keeps for life (its deltas replay under them).
    pub async fn create_map(&self, map: &str, req: MapRequest) -> Result<MapInfo, ServiceError> {
        let name = map_name(map)?;
        let wanted = req
            .thresholds
            .unwrap_or_else(|| self.inner.config.merge.clone());
        if name.is_default() {
            return Err(ServiceError::Conflict {
                code: "map_exists",
                field: "map".into(),
                message: "the default map always exists, with the server's thresholds".into(),
            });
        }
        let json = serde_json::to_value(&wanted)
            .map_err(|e| ServiceError::Internal(format!("thresholds: {e}")))?;
        // Distances, counts and cosines alike: none is meaningful below 0.
        if let Some((k, _)) = json
            .as_object()
            .and_then(|o| o.iter().find(|(_, v)| v.as_f64().is_some_and(|x| x < 0.0)))
        {
            return Err(ServiceError::invalid(
                "bad_thresholds",
                format!("thresholds.{k}"),
                "a threshold cannot be negative",
            ));
        }
        let json = json.to_string();
        let stored = self.inner.deployment.home.create_map(&name, &json).await?;
        let listed = thresholds(&stored)?;
        if listed != wanted {
            return Err(ServiceError::Conflict {
                code: "map_exists",
                field: "thresholds".into(),
                message: format!(
                    "map {name} exists with other thresholds ({}); a map keeps its thresholds \
                     for life",
                    stored.thresholds
                ),
            });
        }
        self.map_named(name.as_str()).await?;
        Ok(map_info(&stored, listed))
    }

    /// `GET /v1/maps`: every map, `default` first.
    pub async fn list_maps(&self) -> Result<MapList, ServiceError> {
        let mut maps = vec![MapInfo {
            name: MapName::default_map(),
            thresholds: self.inner.config.merge.clone(),
            created_at: None,
        }];
        for stored in self.inner.deployment.home.list_maps().await? {
            let t = thresholds(&stored)?;
            maps.push(map_info(&stored, t));
        }
        Ok(MapList { maps })
    }

    /// The maps open besides this one (the default map's; none for another).
    pub(super) fn other_maps(&self) -> Vec<MapService> {
        self.inner.maps.as_ref().map(Maps::all).unwrap_or_default()
    }

    /// Closes every other map (the deployment closes): none opens after.
    pub(super) async fn close_other_maps(&self) {
        let Some(m) = &self.inner.maps else {
            return;
        };
        // Waits for a map being opened, so that it is closed too.
        let _opening = m.opening.lock().await;
        let open = m.open.lock().ok().and_then(|mut o| o.take());
        for s in open.unwrap_or_default().into_values() {
            // Boxed: `close` is what calls this, on the default map.
            Box::pin(s.close()).await;
        }
    }
}

fn map_info(stored: &StoredMap, thresholds: MergeConfig) -> MapInfo {
    MapInfo {
        name: stored.name.clone(),
        thresholds,
        created_at: Some(stored.created_at.clone()),
    }
}
