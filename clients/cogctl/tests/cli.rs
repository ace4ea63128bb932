//! cogctl end to end: the binary as a user runs it.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{assert_ok, cogctl, render_run, repo};

use cograph_core::graph::Feature;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::{DecodeLimits, decode_delta};

fn vocabulary() -> LabelVocabulary {
    let json = std::fs::read_to_string(repo().join("data/embeddings/vocab.json")).unwrap();
    LabelVocabulary::from_vocab_json(&json).unwrap()
}

#[test]
fn encode_writes_a_protobuf_delta_that_decodes_to_the_input() {
    let out = cogctl(&[
        "encode",
        "data/examples/robot_a_delta1.json",
        "--validate-threshold",
        "0",
    ]);
    assert_ok(&out);
    let d = decode_delta(&out.stdout, &vocabulary(), &DecodeLimits::default()).unwrap();
    assert_eq!(d.robot.as_str(), "robot_a");
    assert_eq!(d.nodes.len(), 7);
    assert!(
        d.nodes
            .iter()
            .all(|n| matches!(n.feature, Feature::Code(ref c) if c.len() == 3))
    );
    // The default ladder; validation off codes every node at its first tier.
    assert_eq!(d.codec.as_ref().unwrap().id, "minilm-indoor-ladder");
    assert_eq!(d.added_edges.len(), 6);
    // Well under the 22 bytes per node of the paper even for this small delta.
    assert!(out.stdout.len() < 22 * 7 + 40, "{} bytes", out.stdout.len());
}

#[test]
fn encode_with_validation_can_send_nodes_raw() {
    // A threshold of 1 is the strictest rule: decoded top-1 must be the raw top-1.
    let out = cogctl(&[
        "encode",
        "data/examples/robot_a_delta1.json",
        "--validate-threshold",
        "1",
    ]);
    assert!(out.status.success());
    let d = decode_delta(&out.stdout, &vocabulary(), &DecodeLimits::default()).unwrap();
    let raw = d
        .nodes
        .iter()
        .filter(|n| n.feature.dense_len().is_some())
        .count();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("{raw} raw")), "{stderr}");
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "sofa", "feature": [1, 2]}]}"#).unwrap();
    let out = cogctl(&["encode", bad.to_str().unwrap(), "--robot", "r1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dimension 2, expected 384"), "{err}");
    assert!(!err.contains("panicked"));

    let out = cogctl(&[
        "encode",
        "data/examples/robot_a_delta1.json",
        "--codec",
        "no-such-codec",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown codec"));
}

#[test]
fn train_then_eval_writes_a_loadable_codec_and_a_json_report() {
    let dir = tempfile::tempdir().unwrap();
    let codec = dir.path().join("tiny.safetensors");
    let report = dir.path().join("report.json");
    let out = cogctl(&[
        "codec",
        "train",
        "--id",
        "tiny-k3",
        "--epochs",
        "2",
        "--domain",
        "indoor",
        "--out",
        codec.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let out = cogctl(&[
        "codec",
        "eval",
        "--codec",
        codec.to_str().unwrap(),
        "--held-out",
        "--json",
        report.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("| indoor |") && table.contains("| name_free |"),
        "{table}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["codec"], "tiny-k3");
    for split in ["indoor", "other", "name_free"] {
        for kind in ["raw", "decoded", "delivered"] {
            let top5 = r["splits"][split][kind]["top5"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&top5));
        }
    }
    // Raw features do not depend on the codec: the held-out indoor raw top-5
    // is the table's own (0.870 on the shipped table).
    assert!(r["splits"]["indoor"]["raw"]["top5"].as_f64().unwrap() > 0.8);
}

#[test]
fn every_command_has_help() {
    for args in [
        vec!["--help"],
        vec!["codec", "--help"],
        vec!["codec", "train", "--help"],
        vec!["codec", "eval", "--help"],
        vec!["encode", "--help"],
        vec!["sim", "--help"],
        vec!["sim", "eval", "--help"],
        vec!["alignments", "--help"],
        vec!["frames", "render", "--help"],
        vec!["build", "--help"],
        vec!["build", "eval", "--help"],
        vec!["agent", "--help"],
        vec!["export", "--help"],
        vec!["crash-test", "--help"],
        vec!["load", "--help"],
        vec!["token", "create", "--help"],
        vec!["token", "list", "--help"],
        vec!["token", "revoke", "--help"],
        vec!["model", "fetch", "--help"],
        vec!["view", "--help"],
    ] {
        let out = cogctl(&args);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"));
    }
}

/// The demo of the README, through the real binary: two robots pushed to a
/// server on port 0, then `robots` and `query`.
#[test]
fn push_robots_map_and_query_against_a_running_server() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.path().join("c.db"),
        cograph_server::ServiceConfig::default(),
    ));
    let url = server.client.base().to_owned();
    let run = |args: &[&str]| {
        let mut all = args.to_vec();
        all.extend(["--server", &url]);
        let out = cogctl(&all);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let a = run(&[
        "push",
        "--robot",
        "robot_a",
        "--json",
        "data/examples/robot_a_delta1.json",
    ]);
    assert!(a.contains("\"version\":1"), "{a}");
    let b = run(&[
        "push",
        "--robot",
        "robot_b",
        "--compress",
        "--json",
        "data/examples/robot_b_delta1.json",
    ]);
    let receipt: serde_json::Value = serde_json::from_str(b.trim()).unwrap();
    assert_eq!(receipt["alignment"]["state"], "aligned", "{b}");
    // robot_b saw six of robot_a's seven objects: they fuse.
    assert_eq!(receipt["global_nodes_merged"], 6, "{b}");
    let robots: serde_json::Value = serde_json::from_str(&run(&["robots", "--json"])).unwrap();
    assert_eq!(robots["robots"].as_array().unwrap().len(), 2);
    let map: serde_json::Value = serde_json::from_str(&run(&["map", "--json"])).unwrap();
    assert_eq!(map["nodes"].as_array().unwrap().len(), 7 + 3);
    let q: serde_json::Value =
        serde_json::from_str(&run(&["query", "fire extinguisher", "-k", "3", "--json"])).unwrap();
    assert_eq!(q["results"][0]["label"], "fire extinguisher", "{q}");
    // Text the table does not hold is a clear error, not a panic.
    let out = cogctl(&["query", "a purple unicorn", "--server", &url]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--embedding"));
    // Both export formats hold the whole map, features included.
    let spark = dir.path().join("map.spark.json");
    let said = run(&["export", spark.to_str().unwrap()]);
    assert!(said.contains("wrote 10 nodes"), "{said}");
    let g: serde_json::Value = serde_json::from_slice(&std::fs::read(&spark).unwrap()).unwrap();
    assert_eq!(g["nodes"].as_array().unwrap().len(), 10);
    assert_eq!(g["nodes"][0]["attributes"]["type"], "ObjectNodeAttributes");
    assert_eq!(
        g["edges"].as_array().unwrap().len(),
        map["edges"].as_array().unwrap().len()
    );
    let plain = dir.path().join("map.json");
    run(&["export", "--format", "json", plain.to_str().unwrap()]);
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&plain).unwrap()).unwrap();
    assert_eq!(m["nodes"][0]["feature"].as_array().unwrap().len(), 384);
    // A bad time is the service's clear error, and no file is written.
    let never = dir.path().join("never.json");
    let out = cogctl(&[
        "export",
        never.to_str().unwrap(),
        "--at",
        "yesterday",
        "--server",
        &url,
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("RFC 3339"));
    assert!(!never.exists());
    rt.block_on(server.stop());
}

// `cogctl sim eval` over `seeds` scenes with `extra` options: its JSON summary.
fn sim_eval(seeds: &str, extra: &[&str]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("eval.json");
    let mut args = vec![
        "sim",
        "eval",
        "--seeds",
        seeds,
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = cogctl(&args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The table is printed too.
    assert!(String::from_utf8_lossy(&out.stdout).contains("| objects found R_obj |"));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The issue's targets, on a few seeds of each setting, through the binary
/// and a real server: coded and raw runs side by side.
#[test]
fn sim_eval_meets_the_merge_targets_on_a_few_seeds() {
    let known = sim_eval("3", &["--heading", "known"]);
    let unknown = sim_eval("3", &["--heading", "unknown"]);
    let chain = sim_eval(
        "3",
        &[
            "--heading",
            "unknown",
            "--robots",
            "3",
            "--rooms-per-robot",
            "3",
            "--overlap-rooms",
            "1",
        ],
    );
    for (name, doc) in [("known", &known), ("unknown", &unknown), ("chain", &chain)] {
        for variant in ["coded", "raw"] {
            let s = &doc["summary"][variant];
            assert_eq!(s["wrong"], 0, "{name} {variant}: {s}");
            assert_eq!(
                s["pending"], 0,
                "{name} {variant}: robot_c and the rest align: {s}"
            );
            assert!(num(&s["duplicates"]) <= 0.02, "{name} {variant}: {s}");
            assert!(num(&s["r_obj"]) >= 0.95, "{name} {variant}: {s}");
        }
        // Coded R@5 within 5 points of raw, per query kind.
        let coded = doc["summary"]["coded"]["recall"].as_array().unwrap();
        let raw = doc["summary"]["raw"]["recall"].as_array().unwrap();
        for (c, r) in coded.iter().zip(raw) {
            assert!(
                num(&c[2]) >= num(&r[2]) - 0.05,
                "{name}: coded {c} vs raw {r}"
            );
        }
        // Coded nodes are a fraction of raw ones on the wire.
        let kb = |v: &str| num(&doc["summary"][v]["kb_per_robot"]);
        assert!(kb("coded") < 0.3 * kb("raw"), "{name}");
    }
    let med = |d: &serde_json::Value, k: &str| num(&d["summary"]["coded"][k]);
    assert!(med(&known, "median_translation_m") <= 0.05);
    assert!(med(&unknown, "median_translation_m") <= 0.1);
    assert!(med(&unknown, "median_yaw_degrees") <= 1.0);
    // Twin rooms and a chair row: pending is allowed, wrong is not.
    for heading in ["known", "unknown"] {
        let sym = sim_eval("3", &["--layout", "symmetric", "--heading", heading]);
        for variant in ["coded", "raw"] {
            let s = &sym["summary"][variant];
            assert_eq!(s["wrong"], 0, "symmetric {heading} {variant}: {s}");
            assert_eq!(s["conflated"], 0, "symmetric {heading} {variant}: {s}");
        }
    }
}

/// The merge's table per arrival order: twin rooms (with the room that
/// tells them apart) and a classroom grid in every order end with no wrong
/// alignment, and no order ends elsewhere than the batch order.
#[test]
fn sim_eval_ends_right_in_every_arrival_order() {
    let orders = "interleaved,reference-late,streaming,joining";
    for layout in ["twins", "grid"] {
        let doc = sim_eval("2", &["--layout", layout, "--order", orders]);
        let by_order = doc["by_order"].as_array().unwrap();
        assert_eq!(by_order.len(), 5, "batch and the four asked for");
        for o in by_order {
            for variant in ["coded", "raw"] {
                let s = &o[variant];
                assert_eq!(s["wrong"], 0, "{layout} {} {variant}: {s}", o["order"]);
                assert_eq!(s["violations"], 0, "{layout} {} {variant}: {s}", o["order"]);
            }
        }
    }
}

/// `cogctl sim` writes files that `cogctl push` replays into a server;
/// `cogctl alignments` then shows how robot_b was aligned.
#[test]
fn simulated_delta_files_replay_through_push_and_show_an_alignment_history() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("scene");
    let out = cogctl(&[
        "sim",
        "--seed",
        "4",
        "--heading",
        "unknown",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("truth.json")).unwrap())
            .unwrap();
    assert_eq!(truth["robots"].as_array().unwrap().len(), 2);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.path().join("s.db"),
        cograph_server::ServiceConfig::default(),
    ));
    let url = server.client.base().to_owned();
    let order = std::fs::read_to_string(out_dir.join("order.txt")).unwrap();
    for line in order.lines() {
        let (robot, file) = line.split_once(' ').unwrap();
        let path = out_dir.join(file);
        let out = cogctl(&[
            "push",
            "--robot",
            robot,
            "--compress",
            path.to_str().unwrap(),
            "--server",
            &url,
        ]);
        assert!(
            out.status.success(),
            "{line}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let out = cogctl(&["alignments", "robot_b", "--json", "--server", &url]);
    assert!(out.status.success());
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let first = &h["alignments"][0];
    assert_eq!(first["kind"], "recognized", "{h}");
    assert!(first["inliers"].as_u64().unwrap() >= first["runner_up"].as_u64().unwrap() + 2);
    // Against the truth: within 0.1 m.
    let want = &truth["robots"][1]["true_alignment"]["translation"];
    let last = h["alignments"].as_array().unwrap().last().unwrap();
    let err: f64 = (0..3)
        .map(|j| (num(&last["translation"][j]) - num(&want[j])).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err <= 0.1, "{err} m: {h}");
    let out = cogctl(&["alignments", "robot_z", "--server", &url]);
    assert!(!out.status.success(), "an unknown robot is an error");
    rt.block_on(server.stop());
}

// Renders robot `index`'s run of house `seed` at 320×240 into `dir`.

/// `frames render --segmentation noisy` takes the model's parameters by
/// name (the truth records the model used) and refuses a wrong one clearly;
/// `build eval` builds and scores a clean and a noisy run.
#[test]
fn noisy_runs_render_and_build_eval_scores_both_settings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("noisy");
    let small = [
        "--width",
        "160",
        "--height",
        "120",
        "--rooms-per-robot",
        "2",
    ];
    let mut args = vec!["frames", "render", "--seed", "2", "--segmentation", "noisy"];
    args.extend(["--noise", "bleed_rate=0.9", "--out", out.to_str().unwrap()]);
    args.extend(small);
    let run = cogctl(&args);
    assert_ok(&run);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    let noise = &truth["config"]["noise"];
    assert_eq!(noise["bleed_rate"].as_f64().unwrap() as f32, 0.9);
    assert_eq!(
        noise["miss_rate"].as_f64().unwrap() as f32,
        0.1,
        "the rest: noisy"
    );
    let mut bad = vec!["frames", "render", "--noise", "bleed=0.9", "--out"];
    bad.push(out.to_str().unwrap());
    let run = cogctl(&bad);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("bleed_rate"), "names the parameters: {err}");
    let json = dir.path().join("eval.json");
    let mut args = vec![
        "build",
        "eval",
        "--seeds",
        "1",
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend(small);
    let run = cogctl(&args);
    assert_ok(&run);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("| clean | full |") && stdout.contains("| noisy | full |"),
        "{stdout}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let summaries = doc["summaries"].as_array().unwrap();
    assert_eq!(summaries.len(), 2);
    for s in summaries {
        assert!(s["eligible"].as_u64().unwrap() > 0, "{s}");
        assert!(s["spurious_fraction"].as_f64().unwrap() <= 1.0);
    }
}

/// Two robots' runs through one house, rendered, then streamed by `cogctl
/// agent` into a real server: the second aligns (no heading: 4 DoF) and the
/// house's objects are in the global map. The first agent starts before the
/// server listens and must retry.
#[test]
fn two_agents_stream_rendered_runs_into_a_server_that_aligns_them() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    render_run(&a, "5", "0");
    render_run(&b, "5", "1");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("truth.json")).unwrap()).unwrap();

    // A free port, then an agent aimed at it before anything listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}");
    let agent = |frames: &Path, robot: &str| {
        Command::new(env!("CARGO_BIN_EXE_cogctl"))
            .args([
                "agent",
                "--frames",
                frames.to_str().unwrap(),
                "--robot",
                robot,
                "--every",
                "24",
            ])
            .args(["--compress", "--give-up-after", "60", "--server", &url])
            .current_dir(repo())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("agent starts")
    };
    let early = agent(&a, "robot_a");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let db = dir.path().join("s.db");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = rt.spawn(async move {
        let service = cograph_server::open(&db, cograph_server::ServiceConfig::default())
            .await
            .unwrap();
        let http = tokio::net::TcpListener::bind(("127.0.0.1", port))
            .await
            .unwrap();
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        cograph_server::run(service, http, grpc, async {
            let _ = stopped.await;
        })
        .await
        .unwrap();
    });
    let out = early.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "robot_a: {err}");
    assert!(
        err.contains("again in"),
        "robot_a never had to retry: {err}"
    );
    let out = agent(&b, "robot_b").wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "robot_b: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    let client = cograph_client::Client::new(url.clone());
    let robots = rt.block_on(client.robots()).unwrap();
    for r in &robots.robots {
        assert_eq!(
            r.alignment.state,
            cograph_core::wire::api::AlignmentState::Aligned,
            "{r:?}"
        );
        assert!(r.version > 3, "several deltas: {r:?}");
    }
    // The objects both robots saw are in the global map once, near their
    // place in robot_a's frame (the global frame).
    let map = rt.block_on(client.map(false)).unwrap();
    let both = truth["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["frames_seen"].as_u64().unwrap() >= 5)
        .collect::<Vec<_>>();
    let near = |o: &serde_json::Value| {
        let p = &o["local_position"];
        map.nodes.iter().any(|n| {
            n.label == o["label"].as_str().unwrap()
                && (0..3)
                    .map(|j| (n.position[j] - p[j].as_f64().unwrap() as f32).powi(2))
                    .sum::<f32>()
                    .sqrt()
                    <= 0.3
        })
    };
    let found = both.iter().filter(|o| near(o)).count();
    assert!(
        found * 100 >= both.len() * 95,
        "{found} of {} objects of robot_a's run",
        both.len()
    );
    let fused = map.nodes.iter().filter(|n| n.members.len() == 2).count();
    assert!(fused >= 5, "only {fused} objects fused from both robots");
    let _ = stop.send(());
    rt.block_on(server).unwrap();
}

#[test]
fn build_writes_delta_files_that_push_accepts() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("f");
    render_run(&frames, "6", "0");
    let out_file = dir.path().join("run.json");
    let out = cogctl(&[
        "build",
        frames.to_str().unwrap(),
        "--out",
        out_file.to_str().unwrap(),
        "--every",
        "48",
        "--robot",
        "robot_a",
    ]);
    assert_ok(&out);
    let files: Vec<_> = (1..=4)
        .map(|k| dir.path().join(format!("run.{k:04}.json")))
        .collect();
    for f in &files {
        assert!(f.exists(), "{} missing", f.display());
    }
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.path().join("s.db"),
        cograph_server::ServiceConfig::default(),
    ));
    let url = server.client.base().to_owned();
    let mut args = vec!["push", "--robot", "robot_a"];
    let names: Vec<String> = files
        .iter()
        .map(|f| f.to_str().unwrap().to_owned())
        .collect();
    args.extend(names.iter().map(String::as_str));
    args.extend(["--server", &url]);
    let out = cogctl(&args);
    assert_ok(&out);
    let robots = rt.block_on(server.client.robots()).unwrap();
    assert_eq!(robots.robots[0].version, 4);
    assert!(robots.robots[0].nodes >= 15);
    let out = cogctl(&["build", "/nonexistent", "--out", "x.json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("camera.json"));
    rt.block_on(server.stop());
}

/// The crash drill in CI: 20 SIGKILLs of the real server binary while three
/// robots stream; nothing acknowledged may be lost (`cogctl crash-test`
/// with its default 100 kills is the full run).
#[test]
fn crash_test_loses_no_acknowledged_delta_over_twenty_kills() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("crash.json");
    let out = cogctl(&[
        "crash-test",
        "--kills",
        "20",
        "--deltas",
        "600",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["kills"], 20, "{r}");
    assert_eq!(r["lost"], 0, "{r}");
    assert_eq!(r["integrity_failures"], 0, "{r}");
    assert_eq!(r["graph_mismatches"], 0, "{r}");
    assert_eq!(r["map_rebuilt_equal"], true, "{r}");
    assert!(r["acknowledged"].as_u64().unwrap() > 100, "{r}");
}

/// A short sustained-load run in CI: zero errors (times are the benchmark's
/// business, not a test's); and the loopback rule.
#[test]
fn a_short_load_run_has_no_errors() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("load.json");
    let out = cogctl(&[
        "load",
        "--robots",
        "4",
        "--rate",
        "5",
        "--qps",
        "10",
        "--seconds",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(r["ingest"]["errors"], 0, "{r}");
    assert_eq!(r["query"]["errors"], 0, "{r}");
    assert!(r["ingest"]["ok"].as_u64().unwrap() >= 4 * 5, "{r}");
    assert!(r["query"]["ok"].as_u64().unwrap() >= 10, "{r}");
    assert!(r["map_nodes"].as_u64().unwrap() > 0, "{r}");
    let out = cogctl(&["load", "--server", "http://10.1.2.3:8080", "--seconds", "1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("loopback"));
}

/// `cogctl token`: the first admin token straight into the database, then
/// a robot token through the service with it, listed and revoked.
#[test]
fn tokens_are_made_listed_and_revoked_from_the_cli() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let server = rt.block_on(cograph_tests::TestServer::start(
        &db,
        cograph_server::ServiceConfig {
            auth: true,
            ..Default::default()
        },
    ));
    let url = server.http_url.clone();
    let ok = |out: Output| {
        assert_ok(&out);
        String::from_utf8(out.stdout).unwrap().trim().to_owned()
    };
    let db_arg = db.to_str().unwrap();
    let admin = ok(cogctl(&[
        "token", "create", "--role", "admin", "--db", db_arg,
    ]));
    assert!(admin.starts_with("cg_"));
    // A missing database is one line saying so, even with RUST_BACKTRACE set.
    let missing = dir.path().join("missing.db");
    let out = Command::new(env!("CARGO_BIN_EXE_cogctl"))
        .args(["token", "create", "--role", "admin", "--db"])
        .arg(&missing)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("no such file"), "{err}");
    assert!(!missing.exists(), "nothing created");
    let robot = ok(cogctl(&[
        "token", "create", "--role", "robot", "--robot", "robot_a", "--server", &url, "--token",
        &admin,
    ]));
    // The robot token reads; it cannot list tokens.
    ok(cogctl(&["robots", "--server", &url, "--token", &robot]));
    let out = cogctl(&["token", "list", "--server", &url, "--token", &robot]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("403"));
    let listed: serde_json::Value = serde_json::from_str(&ok(cogctl(&[
        "token", "list", "--json", "--server", &url, "--token", &admin,
    ])))
    .unwrap();
    assert_eq!(listed.as_array().unwrap().len(), 2);
    let id = robot.split('_').nth(1).unwrap();
    ok(cogctl(&[
        "token", "revoke", id, "--server", &url, "--token", &admin,
    ]));
    let out = cogctl(&["robots", "--server", &url, "--token", &robot]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("401"));
    // Without a token at all: refused, with the reason.
    let out = cogctl(&["robots", "--server", &url]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("no token"));
    rt.block_on(server.stop());
}
