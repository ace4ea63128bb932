//! The team map on generated two-robot scenes: alignment by heading and the
//! translation vote, fusion of shared objects, replay, updates and removals.

use cograph_core::graph::{Edge, GraphDelta};
use cograph_core::merge::{AlignMode, MapQuery, MergeConfig, TeamMap};
use cograph_core::scenario::{Scene, SceneConfig};

use crate::fixtures::{default_codec, map_nodes, table};

fn scene(seed: u64) -> Scene {
    Scene::generate(
        &table(),
        &SceneConfig {
            seed,
            ..SceneConfig::default()
        },
    )
}

fn team() -> TeamMap {
    TeamMap::with_matching_codec(MergeConfig::default(), default_codec())
}

fn ingest_all(team: &mut TeamMap, scene: &Scene) {
    for r in &scene.robots {
        team.apply(&r.delta, AlignMode::Search).unwrap();
    }
}

#[test]
fn second_robot_aligns_within_ten_centimetres_and_shared_objects_fuse() {
    for seed in 1..=10 {
        let s = scene(seed);
        let mut team = team();
        ingest_all(&mut team, &s);
        let b = &s.robots[1];
        let got = team
            .robot(&b.robot)
            .and_then(|r| r.alignment())
            .unwrap_or_else(|| panic!("seed {seed}: robot_b pending"));
        let want = s.true_alignment(1);
        let err: f32 = (0..3)
            .map(|j| (got.transform.translation[j] - want.translation[j]).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(err <= 0.1, "seed {seed}: translation error {err} m");
        // One global node per object: shared ones have a member of each robot.
        assert_eq!(team.map().len(), s.objects.len(), "seed {seed}");
        let shared = s.shared_objects();
        let fused = team.map().nodes().filter(|n| n.members.len() == 2).count();
        assert_eq!(fused, shared.len(), "seed {seed}");
    }
}

#[test]
fn replaying_the_decisions_rebuilds_the_same_map() {
    let s = scene(7);
    let mut live = team();
    let mut decisions = Vec::new();
    for r in &s.robots {
        decisions.push(live.apply(&r.delta, AlignMode::Search).unwrap().decisions);
    }
    // Thresholds that would never align: replay must not search.
    let never = MergeConfig {
        n_inlier: 1000,
        ..MergeConfig::default()
    };
    let mut replayed = TeamMap::with_matching_codec(never, default_codec());
    for (r, d) in s.robots.iter().zip(decisions) {
        replayed.apply(&r.delta, AlignMode::Replay(d)).unwrap();
    }
    assert_eq!(map_nodes(&live), map_nodes(&replayed));
    assert_eq!(
        live.map().edges().collect::<Vec<_>>(),
        replayed.map().edges().collect::<Vec<_>>()
    );
}

#[test]
fn a_class_name_query_finds_its_object_first() {
    let t = table();
    let s = scene(3);
    let mut team = team();
    ingest_all(&mut team, &s);
    let names = t.name_rows();
    for o in &s.objects {
        let q = MapQuery {
            embedding: t.embedding(names[o.class].unwrap()).to_vec(),
            k: 1,
            robot: None,
            near: None,
            scan: Default::default(),
            only: None,
        };
        let hit = team.map().query(&q)[0];
        assert_eq!(team.map().node(hit.node).unwrap().label, o.label);
    }
}

#[test]
fn only_ranks_the_listed_nodes_each_once_and_within_the_other_filters() {
    let t = table();
    let s = scene(3);
    let mut team = team();
    ingest_all(&mut team, &s);
    let map = team.map();
    let ids: Vec<u64> = map.nodes().map(|n| n.id).collect();
    assert!(ids.len() >= 4);
    let query = |only: Option<Vec<u64>>, near: Option<([f32; 3], f32)>| MapQuery {
        embedding: t.embedding(0).to_vec(),
        k: ids.len(),
        robot: None,
        near,
        scan: Default::default(),
        only,
    };
    let hits = |q: &MapQuery| -> Vec<u64> { map.query(q).iter().map(|h| h.node).collect() };
    // A listed node twice, and one that does not exist.
    let listed = vec![ids[1], ids[3], ids[1], u64::MAX];
    let mut got = hits(&query(Some(listed), None));
    got.sort_unstable();
    assert_eq!(got, vec![ids[1], ids[3]]);
    // With `near`, the listed nodes inside the ball only.
    let at = map.node(ids[1]).unwrap().position;
    let inside = map.within(at, 0.01);
    let got = hits(&query(Some(vec![ids[1], ids[3]]), Some((at, 0.01))));
    assert_eq!(
        got,
        inside
            .into_iter()
            .filter(|&i| i == ids[1] || i == ids[3])
            .collect::<Vec<_>>()
    );
}

#[test]
fn removals_and_updates_reach_the_global_nodes() {
    let s = scene(2);
    let mut team = team();
    ingest_all(&mut team, &s);
    let b = &s.robots[1];
    let shared = s.shared_objects()[0];
    let node_b = b.seen.iter().find(|&&(o, _)| o == shared).unwrap().1;
    let g = team
        .robot(&b.robot)
        .unwrap()
        .global_node_of(node_b)
        .unwrap();
    assert_eq!(team.map().node(g).unwrap().members.len(), 2);
    let edges_before = team.map().edge_count();

    let mut d2 = GraphDelta::new(b.robot.clone(), 2);
    d2.removed_nodes = vec![node_b];
    let out = team.apply(&d2, AlignMode::Search).unwrap();
    assert!(out.changes.upserted.contains(&g));
    assert_eq!(team.map().node(g).unwrap().members.len(), 1);
    assert!(
        team.robot(&b.robot)
            .unwrap()
            .global_node_of(node_b)
            .is_none()
    );
    assert!(team.map().edge_count() <= edges_before);

    // A node only robot_b has, removed: its global node goes.
    let only_b = b
        .seen
        .iter()
        .find(|&&(o, _)| !s.shared_objects().contains(&o))
        .unwrap()
        .1;
    let gb = team
        .robot(&b.robot)
        .unwrap()
        .global_node_of(only_b)
        .unwrap();
    let mut d3 = GraphDelta::new(b.robot.clone(), 3);
    d3.removed_nodes = vec![only_b];
    let out = team.apply(&d3, AlignMode::Search).unwrap();
    assert!(out.changes.removed.contains(&gb));
    assert!(team.map().node(gb).is_none());

    // An edge added and removed again leaves the edge set as it was.
    let ids: Vec<u32> = team
        .robot(&b.robot)
        .unwrap()
        .graph()
        .nodes()
        .keys()
        .copied()
        .collect();
    let e = (0..ids.len())
        .flat_map(|i| (i + 1..ids.len()).map(move |j| (i, j)))
        .map(|(i, j)| Edge::new(ids[i], ids[j]).unwrap())
        .find(|e| !team.robot(&b.robot).unwrap().graph().edges().contains(e))
        .unwrap();
    let before: Vec<_> = team.map().edges().collect();
    let mut d4 = GraphDelta::new(b.robot.clone(), 4);
    d4.added_edges = vec![e];
    team.apply(&d4, AlignMode::Search).unwrap();
    let mut d5 = GraphDelta::new(b.robot.clone(), 5);
    d5.removed_edges = vec![e];
    team.apply(&d5, AlignMode::Search).unwrap();
    assert_eq!(team.map().edges().collect::<Vec<_>>(), before);
}
