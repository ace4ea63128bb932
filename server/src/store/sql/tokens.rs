//! The `tokens` table: what [`crate::auth`] checks.

use cograph_core::wire::MapName;
use cograph_core::wire::api::{Role, TokenView};
use sqlx::Row;

use super::Backend;
use crate::auth::{IssuedToken, Principal};
use crate::store::{StoreError, now};

impl Backend {
    /// Stores a new token's hash with its role, robot, label and maps
    /// (empty: every map).
    pub async fn create_token(
        &self,
        issued: &IssuedToken,
        role: Role,
        robot: Option<&str>,
        label: &str,
        maps: &[MapName],
    ) -> Result<TokenView, StoreError> {
        let created_at = now();
        sqlx::query(
            "INSERT INTO tokens (id, hash, role, robot, label, created_at, maps)
             VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(&issued.id)
        .bind(&issued.hash)
        .bind(role.as_str())
        .bind(robot)
        .bind(label)
        .bind(&created_at)
        .bind(join_maps(maps))
        .execute(&self.pool)
        .await?;
        Ok(TokenView {
            id: issued.id.clone(),
            role,
            robot: robot.map(Into::into),
            label: label.into(),
            created_at,
            revoked_at: None,
            maps: maps.to_vec(),
        })
    }

    /// Every token, revoked ones included, oldest first.
    pub async fn list_tokens(&self) -> Result<Vec<TokenView>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, role, robot, label, created_at, revoked_at, maps FROM tokens
             ORDER BY created_at, id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(TokenView {
                    id: r.try_get("id")?,
                    role: role(&r.try_get::<String, _>("role")?)?,
                    robot: r.try_get("robot")?,
                    label: r.try_get("label")?,
                    created_at: r.try_get("created_at")?,
                    revoked_at: r.try_get("revoked_at")?,
                    maps: split_maps(&r.try_get::<String, _>("maps")?)?,
                })
            })
            .collect()
    }

    /// Revokes token `id`; false when there is no live token of that id.
    pub async fn revoke_token(&self, id: &str) -> Result<bool, StoreError> {
        let done =
            sqlx::query("UPDATE tokens SET revoked_at = $1 WHERE id = $2 AND revoked_at IS NULL")
                .bind(now())
                .bind(id)
                .execute(&self.pool)
                .await?;
        Ok(done.rows_affected() == 1)
    }

    /// The live token whose hash is `hash`.
    pub async fn find_token(&self, hash: &str) -> Result<Option<Principal>, StoreError> {
        let row = sqlx::query(
            "SELECT id, role, robot, maps FROM tokens WHERE hash = $1 AND revoked_at IS NULL",
        )
        .bind(hash)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            Ok(Principal {
                token_id: r.try_get("id")?,
                role: role(&r.try_get::<String, _>("role")?)?,
                robot: r.try_get("robot")?,
                maps: split_maps(&r.try_get::<String, _>("maps")?)?,
            })
        })
        .transpose()
    }

    /// Whether any live admin token exists (the server says how to make one
    /// when not).
    pub async fn has_admin_token(&self) -> Result<bool, StoreError> {
        let n: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM tokens WHERE role = 'admin' AND revoked_at IS NULL",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(n > 0)
    }
}

// The stored form of a token's maps: comma-separated ('' for every map).
fn join_maps(maps: &[MapName]) -> String {
    maps.iter()
        .map(MapName::as_str)
        .collect::<Vec<_>>()
        .join(",")
}

fn split_maps(s: &str) -> Result<Vec<MapName>, StoreError> {
    s.split(',')
        .filter(|m| !m.is_empty())
        .map(|m| MapName::new(m).map_err(|_| StoreError::Corrupt(format!("token map {m:?}"))))
        .collect()
}

fn role(s: &str) -> Result<Role, StoreError> {
    s.parse()
        .map_err(|_| StoreError::Corrupt(format!("token role {s:?}")))
}
