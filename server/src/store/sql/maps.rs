//! The `maps` table: the maps of the deployment besides `default`, kept in
//! the default map's database.

use cograph_core::wire::MapName;
use sqlx::Row;

use super::Backend;
use crate::store::{StoreError, StoredMap, now};

impl Backend {
    /// Lists `name` with `thresholds` (JSON) unless it is listed: the map
    /// as listed, made now or before (with the thresholds it was made with).
    pub async fn create_map(
        &self,
        name: &MapName,
        thresholds: &str,
    ) -> Result<StoredMap, StoreError> {
        sqlx::query(
            "INSERT INTO maps (name, thresholds, created_at) VALUES ($1, $2, $3)
             ON CONFLICT (name) DO NOTHING",
        )
        .bind(name.as_str())
        .bind(thresholds)
        .bind(now())
        .execute(&self.pool)
        .await?;
        self.find_map(name)
            .await?
            .ok_or_else(|| StoreError::Corrupt(format!("map {name} after listing it")))
    }

    /// The listed map `name`.
    pub async fn find_map(&self, name: &MapName) -> Result<Option<StoredMap>, StoreError> {
        let row = sqlx::query("SELECT name, thresholds, created_at FROM maps WHERE name = $1")
            .bind(name.as_str())
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(stored_map).transpose()
    }

    /// Every listed map, by name.
    pub async fn list_maps(&self) -> Result<Vec<StoredMap>, StoreError> {
        let rows = sqlx::query("SELECT name, thresholds, created_at FROM maps ORDER BY name")
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(stored_map).collect()
    }
}

fn stored_map(r: &super::DbRow) -> Result<StoredMap, StoreError> {
    let name: String = r.try_get("name")?;
    Ok(StoredMap {
        name: MapName::new(name.as_str())
            .map_err(|_| StoreError::Corrupt(format!("map name {name:?}")))?,
        thresholds: r.try_get("thresholds")?,
        created_at: r.try_get("created_at")?,
    })
}
