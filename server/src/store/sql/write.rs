//! Storing a batch of deltas (`write_batch`): each delta's row, the node
//! and edge rows it starts and ends, its decisions, and with it its timeline
//! rows and saved map, all in one transaction.

use cograph_core::graph::NodeId;
use sqlx::{QueryBuilder, Row};

use super::{Backend, Db, dialect, snapshot, timeline};
use crate::store::{DeltaWrite, ROWS_PER_STATEMENT, StoreError, now};

impl Backend {
    /// Stores `writes` in one transaction, in order: all or none. One
    /// commit (and, with `Durability::Full`, one fsync) for the whole batch.
    pub async fn write_batch(&self, writes: &[DeltaWrite<'_>]) -> Result<Option<i64>, StoreError> {
        let at = now();
        let mut tx = self.pool.begin().await?;
        // First: a writer that lost its lease stores nothing.
        self.fence(&mut tx).await?;
        let mut last = None;
        for w in writes {
            let order = write_one(&mut tx, w, &at).await?;
            last = Some(order);
            timeline::insert(&mut tx, order, w.map_change, w.map_view).await?;
            if let Some(s) = w.snapshot {
                snapshot::insert(&mut tx, order, s).await?;
            }
        }
        if let Some(notify) = dialect::NOTIFY {
            sqlx::query(notify).execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(last)
    }
}

// One delta's rows, in the batch's transaction; its ingest order.
async fn write_one(
    tx: &mut sqlx::Transaction<'_, Db>,
    w: &DeltaWrite<'_>,
    at: &str,
) -> Result<i64, StoreError> {
    let d = w.delta;
    let robot = d.robot.as_str();
    let v = d.seq as i64;
    // A robot's row is made with its first delta (seq 1: the writer takes a
    // robot's deltas in order from 1, and no row is ever deleted), so a later
    // delta spends no statement on it.
    if d.seq <= 1 {
        sqlx::query("INSERT INTO robots (name, created_at) VALUES ($1, $2) ON CONFLICT DO NOTHING")
            .bind(robot)
            .bind(at)
            .execute(&mut **tx)
            .await?;
    }
    let order: i64 = sqlx::query(
        "INSERT INTO deltas (robot, seq, content_hash, codec, heading, explored, bytes, receipt, received_at, tier_counts)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) RETURNING ingest_order",
    )
    .bind(robot)
    .bind(v)
    .bind(&w.content_hash[..])
    .bind(d.codec.as_ref().map(|c| c.id.as_str()))
    .bind(d.heading.map(f64::from))
    .bind(crate::store::rows::pack_cells(&d.explored))
    .bind(w.bytes as i64)
    .bind(&w.receipt)
    .bind(at)
    .bind(crate::store::rows::tier_counts_json(w.tier_counts))
    .fetch_one(&mut **tx)
    .await?
    .try_get(0)?;
    // Rows go in a few statements per delta, not one per node: each
    // statement is a round trip (to SQLite's thread, or to PostgreSQL).
    let kept = |id: &NodeId| w.unchanged.binary_search(id).is_ok();
    let touched: Vec<i64> = d
        .removed_nodes
        .iter()
        .chain(d.nodes.iter().map(|n| &n.id).filter(|id| !kept(id)))
        .map(|&id| id as i64)
        .collect();
    for chunk in touched.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::<Db>::new("UPDATE node_versions SET to_version = ");
        q.push_bind(v)
            .push(" WHERE robot = ")
            .push_bind(robot)
            .push(" AND to_version IS NULL AND node IN (");
        let mut ids = q.separated(", ");
        for id in chunk {
            ids.push_bind(*id);
        }
        q.push(")");
        q.build().execute(&mut **tx).await?;
    }
    let mut rows = Vec::with_capacity(d.nodes.len());
    for (n, code) in d.nodes.iter().zip(w.codes).filter(|(n, _)| !kept(&n.id)) {
        if n.feature.code().is_some() {
            return Err(StoreError::Corrupt(format!(
                "node {} reached the store coded",
                n.id
            )));
        }
        let code = code
            .as_ref()
            .map(|c| c.iter().map(|&b| b as u8).collect::<Vec<u8>>());
        // A coded node's feature is its code decoded: the code alone is
        // kept (3 bytes, not 1.5 KB), and decoded again on replay.
        let (feature, raw_scale) = match &code {
            Some(_) => (Vec::new(), None),
            None => crate::store::rows::feature_blob(&n.feature).unwrap_or_default(),
        };
        rows.push((n, code, feature, raw_scale));
    }
    for chunk in rows.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::<Db>::new(
            "INSERT INTO node_versions (robot, node, from_version, x, y, z, sx, sy, sz, label, code, feature, raw_scale) ",
        );
        q.push_values(chunk, |mut b, (n, code, feature, raw_scale)| {
            b.push_bind(robot)
                .push_bind(n.id as i64)
                .push_bind(v)
                .push_bind(n.position[0] as f64)
                .push_bind(n.position[1] as f64)
                .push_bind(n.position[2] as f64)
                .push_bind(n.size[0] as f64)
                .push_bind(n.size[1] as f64)
                .push_bind(n.size[2] as f64)
                .push_bind(n.label.as_str())
                .push_bind(code.as_deref())
                .push_bind(feature.as_slice())
                .push_bind(*raw_scale);
        });
        q.build().execute(&mut **tx).await?;
    }
    for chunk in w.closed_edges.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::<Db>::new("UPDATE edge_versions SET to_version = ");
        q.push_bind(v)
            .push(" WHERE robot = ")
            .push_bind(robot)
            .push(" AND to_version IS NULL AND (a, b) IN (VALUES ");
        let mut pairs = q.separated(", ");
        for e in chunk {
            pairs
                .push("(")
                .push_bind_unseparated(e.low() as i64)
                .push_unseparated(", ")
                .push_bind_unseparated(e.high() as i64)
                .push_unseparated(")");
        }
        q.push(")");
        q.build().execute(&mut **tx).await?;
    }
    for chunk in w.opened_edges.chunks(ROWS_PER_STATEMENT) {
        let mut q =
            QueryBuilder::<Db>::new("INSERT INTO edge_versions (robot, a, b, from_version) ");
        q.push_values(chunk, |mut b, e| {
            b.push_bind(robot)
                .push_bind(e.low() as i64)
                .push_bind(e.high() as i64)
                .push_bind(v);
        });
        q.build().execute(&mut **tx).await?;
    }
    for dec in w.decisions {
        let t = dec.alignment.transform;
        sqlx::query(
            "INSERT INTO alignments (ingest_order, robot, robot_version, yaw, tx, ty, tz, matched_pairs, inliers, runner_up, conflicts, kind, via, decided_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
        )
        .bind(order)
        .bind(dec.robot.as_str())
        .bind(dec.robot_version as i64)
        .bind(t.yaw as f64)
        .bind(t.translation[0] as f64)
        .bind(t.translation[1] as f64)
        .bind(t.translation[2] as f64)
        .bind(dec.alignment.matched_pairs as i64)
        .bind(dec.alignment.inliers as i64)
        .bind(dec.alignment.runner_up as i64)
        .bind(dec.alignment.conflicts as i64)
        .bind(dec.kind.as_str())
        .bind(dec.via.as_ref().map(|v| v.as_str()))
        .bind(at)
        .execute(&mut **tx)
        .await?;
    }
    Ok(order)
}
