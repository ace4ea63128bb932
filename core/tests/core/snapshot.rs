//! Saved team maps: a map loaded from its bytes goes on exactly as the one
//! that was saved (live search included), and bytes of another form or made
//! under other thresholds are told apart.

use cograph_core::merge::{AlignMode, AlignmentKind, MergeConfig, SnapshotError, TeamMap};
use cograph_core::simulation::{Layout, Order, SimConfig, Simulation};

use crate::fixtures::{default_codec, map_nodes, table};

fn team() -> TeamMap {
    TeamMap::with_matching_codec(MergeConfig::default(), default_codec())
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
    // The form leads: another one is refused by name.
    let mut other = bytes.clone();
    other[0] = 9;
    assert!(matches!(
        TeamMap::load(MergeConfig::default(), Some(default_codec()), &other),
        Err(SnapshotError::Format { found: 9 })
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
    let mut saved: std::collections::HashMap<String, (u64, Vec<u8>)> = Default::default();
    let (mut left_out, mut checked) = (0, 0);
    for (_, d) in sim.arrivals(Order::Interleaved) {
        t.apply(&d, AlignMode::Search).unwrap();
        let full = t.save().unwrap();
        let part = t
            .save_leaving_out(|r, e| saved.get(r.as_str()).is_some_and(|(s, _)| *s == e))
            .unwrap();
        let mut joined = Vec::new();
        for (p, whole) in part.pieces().iter().zip(full.pieces()) {
            let bytes = whole.bytes().unwrap().to_vec();
            match (p.bytes(), p.robot()) {
                (Some(b), _) => assert_eq!(b.to_vec(), bytes),
                (None, Some(r)) => {
                    assert_eq!(saved[r.as_str()].1, bytes, "{r} left out, but changed");
                    left_out += 1;
                }
                (None, None) => panic!("the global map's piece left out"),
            }
            joined.extend(p.bytes().map_or_else(
                || saved[p.robot().unwrap().as_str()].1.clone(),
                |b| b.to_vec(),
            ));
            checked += 1;
        }
        // The pieces joined are what loading reads.
        assert_eq!(Some(joined), full.to_vec());
        for p in full.pieces() {
            if let Some(r) = p.robot() {
                saved.insert(r.to_string(), (p.edit(), p.bytes().unwrap().to_vec()));
            }
        }
    }
    assert!(left_out > 0, "no robot was left out of {checked} pieces");
    assert!(left_out < checked, "every robot was left out");
}
