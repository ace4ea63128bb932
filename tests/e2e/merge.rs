//! Two robots whose frames differ by a known yaw and translation see
//! overlapping parts of one scene; the second aligns, shared objects fuse,
//! a class-name query finds its object, and a restart gives the same map.

use cograph_core::wire::JsonDelta;
use cograph_core::wire::api::{AlignmentState, QueryRequest};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, scene, table};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_align_fuse_answer_queries_and_survive_a_restart() {
    let t = table();
    let names = t.name_rows();
    for seed in [11, 12, 13] {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("cograph.db");
        let s = scene(&t, seed);
        let server = TestServer::start(&db, ServiceConfig::default()).await;
        let c = &server.client;
        let (a, b) = (&s.robots[0], &s.robots[1]);

        // Robot A sends raw features as JSON, robot B codes them and sends protobuf.
        let ra = c
            .push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
            .await
            .unwrap();
        assert_eq!(
            ra.alignment.state,
            AlignmentState::Aligned,
            "the first robot is the frame"
        );
        assert_eq!(ra.global_nodes_created, a.seen.len());
        let rb = c
            .push_protobuf(b.robot.as_str(), coded_protobuf(&b.delta))
            .await
            .unwrap();
        assert_eq!(
            rb.alignment.state,
            AlignmentState::Aligned,
            "seed {seed}: {rb:?}"
        );
        let want = s.true_alignment(1);
        let got = rb.alignment.translation.unwrap();
        let err = (0..3)
            .map(|j| (got[j] - want.translation[j]).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(err <= 0.1, "seed {seed}: translation error {err} m");
        let shared = s.shared_objects();
        assert_eq!(rb.global_nodes_merged, shared.len(), "seed {seed}");

        // Each shared object is one global node with a member of each robot.
        let map = c.map(false).await.unwrap();
        assert_eq!(map.nodes.len(), s.objects.len(), "seed {seed}");
        for &o in &shared {
            let na = a.seen.iter().find(|&&(i, _)| i == o).unwrap().1;
            let nb = b.seen.iter().find(|&&(i, _)| i == o).unwrap().1;
            let holders: Vec<_> = map
                .nodes
                .iter()
                .filter(|n| {
                    n.members
                        .iter()
                        .any(|m| m.robot == "robot_a" && m.node == na)
                        || n.members
                            .iter()
                            .any(|m| m.robot == "robot_b" && m.node == nb)
                })
                .collect();
            assert_eq!(holders.len(), 1, "seed {seed}: object {o} split");
            assert_eq!(holders[0].members.len(), 2);
        }

        // A class name's embedding finds its object first for at least 90%
        // of the objects (measured: 22, 22 and 24 of 24 on these seeds; the
        // misses are objects described by decoded codes, see the README).
        let mut first = 0;
        for o in &s.objects {
            let q = QueryRequest {
                embedding: t.embedding(names[o.class].unwrap()).to_vec(),
                text: None,
                k: 3,
                robot: None,
                near: None,
                at: None,
                exact: false,
            };
            let r = c.query(&q).await.unwrap();
            first += usize::from(r.results[0].label == o.label);
        }
        eprintln!("seed {seed}: {first} of {} objects first", s.objects.len());
        assert!(
            first * 10 >= s.objects.len() * 9,
            "seed {seed}: {first} of {} first",
            s.objects.len()
        );

        // A restart on the same database gives the identical map.
        let before = c.map(true).await.unwrap();
        let robots_before = c.robots().await.unwrap();
        server.stop().await;
        let server = TestServer::start(&db, ServiceConfig::default()).await;
        assert_eq!(
            server.client.map(true).await.unwrap(),
            before,
            "seed {seed}"
        );
        let robots_after = server.client.robots().await.unwrap();
        for (x, y) in robots_before.robots.iter().zip(&robots_after.robots) {
            assert_eq!(
                (x.version, &x.alignment, x.bytes_received),
                (y.version, &y.alignment, y.bytes_received)
            );
        }
        server.stop().await;
    }
}
