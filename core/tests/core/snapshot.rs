//! Saved team maps: a map loaded from its bytes goes on exactly as the one
//! that was saved (live search included), and bytes of another form or made
//! under other thresholds are told apart.

use cograph_core::graph::RobotName;
use cograph_core::merge::{
    AlignMode, AlignmentKind, MergeConfig, PieceKey, SnapshotError, TeamMap,
};
use cograph_core::simulation::{Layout, Order, SimConfig, Simulation, grid_robot};
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta, encode_delta};

use crate::fixtures::{default_codec, map_nodes, table};

fn team() -> TeamMap {
    TeamMap::with_matching_codec(MergeConfig::default(), default_codec())
}

#[test]
fn a_raw_node_of_its_own_is_queried_by_its_wire_bytes_before_and_after_a_load() {
    // The grid robot's deltas through the wire: their raw features arrive
    // as the wire's bytes, and its nodes (1 m apart) fuse with none.
    let (mut t, grid) = (team(), RobotName::new("grid").unwrap());
    let (rules, vocabulary) = (AcceptRules::shipped(), cograph_core::shipped::vocabulary());
    for d in grid_robot(&table(), &grid, 1500, 500) {
        let bytes = encode_delta(&d, &vocabulary).unwrap();
        let d = accept_delta(DeltaBody::Protobuf(&bytes), Some("grid"), &rules).unwrap();
        t.apply(&d, AlignMode::Search).unwrap();
    }
    assert_eq!(t.map().len(), 1500);
    assert_eq!(t.map().query_rows().wire_rows(), 1500);
    // Each row's floats are its member's, bit for bit.
    let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let graph = t.robots()[&grid].graph();
    for n in t.map().nodes() {
        let member = graph.nodes()[&n.members[0].node].feature.dense().unwrap();
        assert_eq!(bits(&t.map().feature(n.id).unwrap()), bits(&member));
    }
    let bytes = t.save().unwrap().to_vec().unwrap();
    let loaded = TeamMap::load(MergeConfig::default(), Some(default_codec()), &bytes).unwrap();
    assert_eq!(loaded.map().query_rows().wire_rows(), 1500);
    assert_eq!(view(&loaded, false), view(&t, false));
}

// Everything a client can read of a team map, in a comparable form; with
// `attempts`, the evidence of each pending robot's latest failed search too
// (which a replay cannot know: it does not search).
fn view(t: &TeamMap, attempts: bool) -> String {
    let robots: Vec<_> = t
        .robots()
        .iter()
        .map(|(name, s)| {
            (
                name.to_string(),
                s.graph().clone(),
                s.alignment().copied(),
                attempts.then(|| s.last_attempt()),
                s.last_decision(),
            )
        })
        .collect();
    let edges: Vec<_> = t.map().edges().collect();
    format!(
        "{:?}\n{robots:?}\n{edges:?}\n{:?}",
        map_nodes(t),
        t.anchor()
    )
}

// Asserts two views agree, showing where they first part.
fn same(got: &str, want: &str, what: &str) {
    if got != want {
        let at = got
            .char_indices()
            .zip(want.chars())
            .find(|((_, a), b)| a != b)
            .map_or(got.len().min(want.len()), |((i, _), _)| i);
        let from = at.saturating_sub(200);
        panic!(
            "{what}: differs at {at}:\n got …{}\nwant …{}",
            &got[from..(at + 200).min(got.len())],
            &want[from..(at + 200).min(want.len())]
        );
    }
}

#[test]
fn a_loaded_map_goes_on_as_the_saved_one_would_have() {
    // Symmetric houses, interleaved: alignments taken, withdrawn and taken
    // again; the map is saved before every delta but the first.
    let mut withdrawn = 0;
    for seed in 1..=2 {
        let sim = Simulation::generate(
            &table(),
            &SimConfig {
                seed,
                layout: Layout::Symmetric,
                robots: 3,
                heading_known: false,
                ..SimConfig::default()
            },
        );
        let arrivals = sim.arrivals(Order::Interleaved);
        let mut live = team();
        let mut saved = Vec::new();
        let mut decisions = Vec::new();
        for (i, (_, d)) in arrivals.iter().enumerate() {
            if i > 0 {
                saved.push((i, live.save().unwrap().to_vec().unwrap()));
            }
            let out = live.apply(d, AlignMode::Search).unwrap();
            withdrawn += out
                .decisions
                .iter()
                .filter(|x| x.kind == AlignmentKind::Withdrawn)
                .count();
            decisions.push(out.decisions);
        }
        assert!(saved.len() >= 3, "seed {seed}: {} deltas", arrivals.len());
        let want = view(&live, true);
        // What a replay of every delta from the start gives.
        let mut full = team();
        for ((_, d), ds) in arrivals.iter().zip(&decisions) {
            full.apply(d, AlignMode::Replay(ds.clone())).unwrap();
        }
        let want_replayed = view(&full, false);
        for (at, bytes) in saved {
            // Searching on from the loaded map takes the same decisions.
            let mut searched =
                TeamMap::load(MergeConfig::default(), Some(default_codec()), &bytes).unwrap();
            for ((_, d), ds) in arrivals.iter().zip(&decisions).skip(at) {
                let out = searched.apply(d, AlignMode::Search).unwrap();
                assert_eq!(&out.decisions, ds, "seed {seed}, loaded at {at}");
            }
            same(
                &view(&searched, true),
                &want,
                &format!("seed {seed}, searched from {at}"),
            );
            // And replaying the stored decisions on it ends where a replay
            // from the start does.
            let mut replayed =
                TeamMap::load(MergeConfig::default(), Some(default_codec()), &bytes).unwrap();
            for ((_, d), ds) in arrivals.iter().zip(&decisions).skip(at) {
                replayed.apply(d, AlignMode::Replay(ds.clone())).unwrap();
            }
            same(
                &view(&replayed, false),
                &want_replayed,
                &format!("seed {seed}, replayed from {at}"),
            );
        }
    }
    assert!(withdrawn > 0, "no split fell around a withdrawal");
}

#[test]
fn bytes_of_another_form_or_basis_are_told_apart() {
    let sim = Simulation::generate(&table(), &SimConfig::default());
    let mut t = team();
    for (_, d) in sim.arrivals(Order::Batch).into_iter().take(4) {
        t.apply(&d, AlignMode::Search).unwrap();
    }
    let bytes = t.save().unwrap().to_vec().unwrap();
    // The form leads: another one (the one before) is refused by name.
    let mut other = bytes.clone();
    other[0] = 8;
    assert!(matches!(
        TeamMap::load(MergeConfig::default(), Some(default_codec()), &other),
        Err(SnapshotError::Format { found: 8 })
    ));
    // Cut short: refused, not half loaded.
    assert!(matches!(
        TeamMap::load(
            MergeConfig::default(),
            Some(default_codec()),
            &bytes[..bytes.len() / 2]
        ),
        Err(SnapshotError::Decode(_))
    ));
    // The basis names the thresholds and the codec.
    let stricter = TeamMap::with_matching_codec(
        MergeConfig {
            tau_sim: 0.9,
            ..MergeConfig::default()
        },
        default_codec(),
    );
    assert_ne!(stricter.basis(), t.basis());
    assert_ne!(TeamMap::new(MergeConfig::default()).basis(), t.basis());
    assert_eq!(team().basis(), t.basis());
}

// The pieces saved so far: each part's newest stamp and bytes.
type Saved = std::collections::HashMap<PieceKey, (u64, Vec<u8>)>;

// Saves `t` whole and leaving out what `saved` holds, checks that every
// piece left out is, byte for byte, the piece saved before with that
// stamp and that the pieces joined are what loading reads, then notes the
// pieces as saved. (Pieces left out, pieces checked.)
fn save_against(t: &TeamMap, saved: &mut Saved) -> (usize, usize) {
    let full = t.save().unwrap();
    let part = t
        .save_leaving_out(|k, e| saved.get(k).is_some_and(|(s, _)| *s == e))
        .unwrap();
    let (mut left_out, mut joined) = (0, Vec::new());
    for (p, whole) in part.pieces().iter().zip(full.pieces()) {
        assert_eq!(p.key(), whole.key());
        let bytes = whole.bytes().unwrap().to_vec();
        match (p.bytes(), p.key()) {
            (Some(b), _) => joined.extend(b.to_vec()),
            (None, Some(k)) => {
                assert_eq!(saved[k].1, bytes, "{k} left out, but changed");
                joined.extend(&saved[k].1);
                left_out += 1;
            }
            (None, None) => panic!("the top left out"),
        }
    }
    assert_eq!(part.pieces().len(), full.pieces().len());
    // The pieces joined are what loading reads.
    assert_eq!(Some(joined), full.to_vec());
    for p in full.pieces() {
        if let Some(k) = p.key() {
            saved.insert(k.clone(), (p.edit(), p.bytes().unwrap().to_vec()));
        }
    }
    (left_out, full.pieces().len())
}

#[test]
fn a_robot_left_out_of_a_save_is_the_robot_saved_before() {
    // The stamp a robot had when saved, held since, means the very bytes
    // saved: checked after every delta of an interleaved team (robots
    // fusing into one another's global nodes and splitting out again), so
    // two robots of three could be left out each time.
    let sim = Simulation::generate(
        &table(),
        &SimConfig {
            robots: 3,
            ..SimConfig::default()
        },
    );
    let mut t = team();
    let mut saved = Saved::default();
    let (mut left_out, mut checked) = (0, 0);
    for (_, d) in sim.arrivals(Order::Interleaved) {
        t.apply(&d, AlignMode::Search).unwrap();
        let (l, c) = save_against(&t, &mut saved);
        left_out += l;
        checked += c;
    }
    assert!(left_out > 0, "no robot was left out of {checked} pieces");
    assert!(left_out < checked, "every robot was left out");
}

#[test]
fn chunks_of_the_global_map_left_out_are_the_chunks_saved_before() {
    // A map of several chunks of ids, then a team mapping elsewhere: the
    // chunks they do not touch are left out of every save after, and each
    // left out is the chunk saved before.
    let mut t = team();
    let grid = RobotName::new("grid").unwrap();
    for d in grid_robot(&table(), &grid, 9000, 9000) {
        t.apply(&d, AlignMode::Search).unwrap();
    }
    let mut saved = Saved::default();
    let (left_out, pieces) = save_against(&t, &mut saved);
    assert_eq!(left_out, 0);
    let chunks = |t: &TeamMap| {
        t.save()
            .unwrap()
            .pieces()
            .iter()
            .filter(|p| matches!(p.key(), Some(PieceKey::Chunk(_))))
            .count()
    };
    assert!(chunks(&t) >= 3, "{} chunks of {pieces} pieces", chunks(&t));
    let sim = Simulation::generate(
        &table(),
        &SimConfig {
            robots: 2,
            ..SimConfig::default()
        },
    );
    let mut chunks_left_out = 0;
    for (_, d) in sim.arrivals(Order::Interleaved) {
        t.apply(&d, AlignMode::Search).unwrap();
        let before = saved.clone();
        save_against(&t, &mut saved);
        chunks_left_out += saved
            .iter()
            .filter(|(k, (e, _))| {
                matches!(k, PieceKey::Chunk(_)) && before.get(k).is_some_and(|(b, _)| b == e)
            })
            .count();
    }
    assert!(chunks_left_out > 0, "no chunk was left out");
    // What was saved last loads to the map as it is.
    let loaded = TeamMap::load(
        MergeConfig::default(),
        Some(default_codec()),
        &t.save().unwrap().to_vec().unwrap(),
    )
    .unwrap();
    same(&view(&loaded, false), &view(&t, false), "loaded");
}
