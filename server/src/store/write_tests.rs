//! `write_batch` against a real SQLite file: what a group commit stores
//! is what storing its deltas one by one would.

use cograph_core::graph::{Edge, Feature, GraphDelta, Node, NodeId, RobotName};

use super::{DeltaWrite, Store};

fn node(id: NodeId, x: f32) -> Node {
    Node {
        id,
        position: [x, 0.0, 0.0],
        size: [0.5; 3],
        label: "chair".into(),
        feature: Feature::Dense(vec![1.0, 0.0, 0.0]),
    }
}

fn delta(robot: &str, seq: u64, xs: &[(NodeId, f32)]) -> GraphDelta {
    let mut d = GraphDelta::new(RobotName::new(robot).expect("a robot name"), seq);
    d.nodes = xs.iter().map(|&(id, x)| node(id, x)).collect();
    d
}

/// One robot twice in a batch (as group commit joins its deltas), another
/// between: each version reads back as its own delta left it, the second
/// delta's update closing the first's row of the same node.
#[tokio::test]
async fn a_batch_with_one_robot_twice_stores_each_version() {
    let dir = tempfile::tempdir().expect("a temp dir");
    let store = Store::open(&dir.path().join("c.db"))
        .await
        .expect("the store");
    let deltas = [
        delta("a", 1, &[(1, 1.0), (2, 2.0)]),
        delta("b", 1, &[(1, 5.0)]),
        delta("a", 2, &[(1, 1.5), (3, 3.0)]),
    ];
    let codes: Vec<Vec<Option<Vec<i8>>>> =
        deltas.iter().map(|d| vec![None; d.nodes.len()]).collect();
    let counts = Default::default();
    let edges = [Edge::new(1, 2).expect("an edge")];
    let writes: Vec<DeltaWrite<'_>> = deltas
        .iter()
        .zip(&codes)
        .enumerate()
        .map(|(i, (d, c))| DeltaWrite {
            delta: d,
            codes: c,
            tier_counts: &counts,
            content_hash: [i as u8; 32],
            bytes: 1,
            receipt: "{}".into(),
            closed_edges: &[],
            opened_edges: if i == 0 { &edges } else { &[] },
            decisions: &[],
            unchanged: &[],
            map_change: Some(&[]),
            map_view: None,
        })
        .collect();
    let orders = store.write_batch(&writes, &[]).await.expect("stored");
    assert_eq!(orders, [1, 2, 3]);
    let a = RobotName::new("a").expect("a robot name");
    let xs = |g: &super::StoredGraph| -> Vec<(NodeId, f32)> {
        g.nodes.iter().map(|n| (n.id, n.position[0])).collect()
    };
    let v1 = store.graph_at(&a, 1).await.expect("version 1");
    assert_eq!(xs(&v1), [(1, 1.0), (2, 2.0)]);
    assert_eq!(v1.edges, [(1, 2)]);
    let v2 = store.graph_at(&a, 2).await.expect("version 2");
    assert_eq!(xs(&v2), [(1, 1.5), (2, 2.0), (3, 3.0)]);
    assert_eq!(v2.edges, [(1, 2)]);
    let b = store
        .graph_at(&RobotName::new("b").expect("a robot name"), 1)
        .await
        .expect("b's version 1");
    assert_eq!(xs(&b), [(1, 5.0)]);
    // Every delta is stored, in order, with its change.
    let loaded = store.load().await.expect("the history");
    let order: Vec<(String, u64)> = loaded
        .iter()
        .map(|d| (d.delta.robot.to_string(), d.delta.seq))
        .collect();
    assert_eq!(order, [("a".into(), 1), ("b".into(), 1), ("a".into(), 2)]);
    store.close().await;
}

// The saved map of a one-robot team of `nodes` grid nodes, as the store
// takes it after the deltas whose content hashes are `hashes`.
fn saved_map(nodes: usize, hashes: &[[u8; 32]]) -> super::SnapshotWrite {
    use cograph_core::merge::{AlignMode, MergeConfig, TeamMap};
    let robot = RobotName::new("grid").expect("a robot name");
    let mut team = TeamMap::new(MergeConfig::default());
    let table = cograph_core::shipped::table();
    for d in cograph_core::simulation::grid_robot(&table, &robot, nodes, 500) {
        team.apply(&d, AlignMode::Search).expect("applied");
    }
    super::SnapshotWrite {
        basis: team.basis(),
        bytes: team.save().expect("saved"),
        digest: hashes.iter().fold([0; 32], |d, h| super::digest_step(d, h)),
        keep: 4,
        spaced_secs: 0,
        robots: "{}".into(),
    }
}

/// A saved map stored a few parts a batch is read back only once its rows
/// are stored with its last parts, whole; the parts of one that never got
/// its rows (a crash, a failed batch) are deleted when the next save begins.
#[tokio::test]
async fn a_save_stored_a_few_parts_a_batch_is_read_only_once_whole() {
    use super::{PARTS_A_BATCH, SaveAfter, SaveStep};
    let dir = tempfile::tempdir().expect("a temp dir");
    let path = dir.path().join("c.db");
    let store = Store::open(&path).await.expect("the store");
    let deltas: Vec<GraphDelta> = (1..=5).map(|v| delta("a", v, &[(1, v as f32)])).collect();
    let hashes: Vec<[u8; 32]> = (1..=5u8).map(|i| [i; 32]).collect();
    let counts = Default::default();
    let codes = [None];
    let write = |i: usize| DeltaWrite {
        delta: &deltas[i],
        codes: &codes,
        tier_counts: &counts,
        content_hash: hashes[i],
        bytes: 1,
        receipt: "{}".into(),
        closed_edges: &[],
        opened_edges: &[],
        decisions: &[],
        unchanged: &[],
        map_change: Some(&[]),
        map_view: None,
    };
    let first = saved_map(3000, &hashes[..1]);
    let parts = first.parts();
    assert!(parts > 2 * PARTS_A_BATCH, "{parts} parts");
    let step = |save, after, range: std::ops::Range<usize>, finish| SaveStep {
        save,
        after,
        parts: range,
        finish,
    };
    let listed = async || -> Vec<i64> {
        let all = store.snapshots(None).await.expect("the snapshots");
        all.iter().map(|s| s.order).collect()
    };
    // Its first parts with the delta it follows, more with the next: not
    // there yet.
    let a = PARTS_A_BATCH;
    let begun = step(&first, SaveAfter::InBatch(0), 0..a, false);
    let orders = store
        .write_batch(&[write(0)], &[begun])
        .await
        .expect("stored");
    assert_eq!(orders, [1]);
    let more = step(&first, SaveAfter::Stored(1), a..2 * a, false);
    store
        .write_batch(&[write(1)], &[more])
        .await
        .expect("stored");
    assert!(listed().await.is_empty());
    // The rest and its rows: there, and as saved.
    let rest = step(&first, SaveAfter::Stored(1), 2 * a..parts, true);
    store
        .write_batch(&[write(2)], &[rest])
        .await
        .expect("stored");
    assert_eq!(listed().await, [1]);
    let joined = |w: &super::SnapshotWrite| -> Vec<u8> {
        let pieces = w.bytes.pieces().iter().filter_map(|p| p.bytes());
        pieces.flat_map(|b| b.to_vec()).collect()
    };
    let (bytes, digest) = store.read_snapshot(1).await.expect("read back");
    assert!(bytes == joined(&first) && digest == first.digest);

    // Begun after delta 4 and never finished; then one after delta 5, whole.
    let dropped = saved_map(3000, &hashes[..4]);
    let begun = step(&dropped, SaveAfter::InBatch(0), 0..a, false);
    store
        .write_batch(&[write(3)], &[begun])
        .await
        .expect("stored");
    let pool = sqlx::SqlitePool::connect(&format!("sqlite:{}", path.display()))
        .await
        .expect("the file");
    let parts_of = async |order: i64| -> i64 {
        sqlx::query_scalar("SELECT COUNT(*) FROM snapshot_parts WHERE ingest_order = ?")
            .bind(order)
            .fetch_one(&pool)
            .await
            .expect("counted")
    };
    assert_eq!(parts_of(4).await, a as i64);
    let last = saved_map(3000, &hashes);
    let whole = step(&last, SaveAfter::InBatch(0), 0..last.parts(), true);
    store
        .write_batch(&[write(4)], &[whole])
        .await
        .expect("stored");
    assert_eq!(parts_of(4).await, 0, "the unfinished save's parts");
    assert_eq!(listed().await, [5, 1]);
    let (bytes, digest) = store.read_snapshot(5).await.expect("read back");
    assert!(bytes == joined(&last) && digest == last.digest);
    pool.close().await;
    store.close().await;
}
