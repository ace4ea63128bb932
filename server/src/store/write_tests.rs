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
            snapshot: None,
            map_change: Some(&[]),
            map_view: None,
        })
        .collect();
    let last = store.write_batch(&writes).await.expect("stored");
    assert_eq!(last, Some(3));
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
