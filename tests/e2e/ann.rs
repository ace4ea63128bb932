//! The ANN index: once the map holds `[ann] min_nodes` nodes, a query with no
//! filter ranks the index's candidates (and finds what the exact scan
//! finds), an `exact` or filtered query ranks every row, and the index
//! follows nodes added and removed.

use cograph_core::graph::{Feature, GraphDelta, Node, NodeId, RobotName};
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::encode_delta;
use cograph_server::ServiceConfig;
use cograph_server::config::AnnConfig;
use cograph_tests::{TestServer, table};
use rand::{Rng, SeedableRng};

const NODES: usize = 600;

// A feature near row `row` of the table (cosine about 0.9), unit norm.
fn near_row(rng: &mut impl Rng, row: &[f32]) -> Vec<f32> {
    let mut f: Vec<f32> = row
        .iter()
        .map(|x| x + rng.random_range(-0.04..0.04))
        .collect();
    cograph_core::vector::normalize(&mut f);
    f
}

async fn gauge(server: &TestServer, name: &str) -> f64 {
    let text = server.client.metrics().await.unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(&format!("{name} ")))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0.0)
}

// Waits until the index holds `n` nodes.
async fn held(server: &TestServer, n: usize) {
    for _ in 0..600 {
        if gauge(server, "cograph_ann_nodes").await as usize == n {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("the ANN index never held {n} nodes");
}

async fn ids(server: &TestServer, q: &QueryRequest) -> Vec<u64> {
    let answer = server.client.query(q).await.unwrap();
    answer.results.iter().map(|r| r.node).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_large_map_ranks_the_ann_candidates_and_finds_what_the_exact_scan_finds() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        ann: AnnConfig {
            min_nodes: 400,
            follow_ms: 20,
            ..AnnConfig::default()
        },
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&dir.path().join("cograph.db"), config).await;
    assert_eq!(server.client.info().await.unwrap().ann_min_nodes, 400);
    let t = table();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let robot = RobotName::new("robot_a").unwrap();
    let mut delta = GraphDelta::new(robot.clone(), 1);
    delta.nodes = (0..NODES)
        .map(|i| {
            let row = rng.random_range(0..t.rows.len());
            Node {
                id: i as NodeId,
                // 1 m apart: none fuse.
                position: [(i % 30) as f32, (i / 30) as f32, 0.5],
                size: [0.4; 3],
                label: t.classes[t.rows[row].class].name.clone(),
                feature: Feature::Dense(near_row(&mut rng, t.embedding(row))),
            }
        })
        .collect();
    let vocabulary = cograph_core::shipped::vocabulary();
    let push = |d: &GraphDelta| encode_delta(d, &vocabulary).unwrap();
    server
        .client
        .push_protobuf(robot.as_str(), push(&delta))
        .await
        .unwrap();
    held(&server, NODES).await;

    let query = |embedding: Vec<f32>, exact: bool| QueryRequest {
        embedding,
        text: None,
        k: 10,
        robot: None,
        near: None,
        at: None,
        exact,
    };
    let queries: Vec<Vec<f32>> = (0..30)
        .map(|_| {
            let row = rng.random_range(0..t.rows.len());
            near_row(&mut rng, t.embedding(row))
        })
        .collect();
    let mut same = 0;
    for q in &queries {
        let exact = ids(&server, &query(q.clone(), true)).await;
        let ann = ids(&server, &query(q.clone(), false)).await;
        assert_eq!(ann.len(), 10);
        same += ann.iter().filter(|id| exact.contains(id)).count();
    }
    let recall = same as f64 / (10 * queries.len()) as f64;
    assert!(recall >= 0.95, "recall@10 {recall}");
    assert_eq!(gauge(&server, "cograph_ann_queries_total").await, 30.0);

    // A filtered query ranks every row, not the candidates.
    let mut filtered = query(queries[0].clone(), false);
    filtered.robot = Some("robot_a".into());
    assert_eq!(
        ids(&server, &filtered).await,
        ids(&server, &query(queries[0].clone(), true)).await
    );
    assert_eq!(gauge(&server, "cograph_ann_queries_total").await, 30.0);

    // The index follows removals: gone nodes are forgotten, and the map
    // never answers them.
    let mut removal = GraphDelta::new(robot.clone(), 2);
    removal.removed_nodes = (0..100).collect();
    server
        .client
        .push_protobuf(robot.as_str(), push(&removal))
        .await
        .unwrap();
    held(&server, NODES - 100).await;
    let map = server.client.map(false).await.unwrap();
    let live: std::collections::HashSet<u64> = map.nodes.iter().map(|n| n.id).collect();
    assert_eq!(live.len(), NODES - 100);
    for q in &queries {
        let ann = ids(&server, &query(q.clone(), false)).await;
        assert_eq!(ann.len(), 10);
        assert!(ann.iter().all(|id| live.contains(id)));
    }
    server.stop().await;
}

#[test]
fn ann_settings_out_of_range_are_refused() {
    let bad = AnnConfig {
        min_nodes: 10,
        probe: 0,
        ..AnnConfig::default()
    };
    assert!(bad.params().unwrap_err().contains("probe"));
    // Off by default.
    assert_eq!(AnnConfig::default().params(), Ok(None));
    let on = AnnConfig {
        min_nodes: 10,
        ..AnnConfig::default()
    };
    assert!(on.params().unwrap().is_some());
    // The config file's `[ann]` table, with defaults for what it leaves out.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cograph.toml");
    std::fs::write(&file, "[ann]\nmin_nodes = 5000\nprobe = 8\n").unwrap();
    let read = ServiceConfig::from_file(&file).unwrap().ann;
    assert_eq!((read.min_nodes, read.probe), (5000, 8));
    assert_eq!(read.lists, AnnConfig::default().lists);
    std::fs::write(&file, "[ann]\nef = 64\n").unwrap();
    assert!(
        ServiceConfig::from_file(&file).is_err(),
        "unknown keys are refused"
    );
}
