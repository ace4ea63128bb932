//! ROS 2 bags in: a rendered run written as a rosbag2 bag by a writer
//! nobody on this project wrote (the `rosbags` package from PyPI, through
//! `scripts/frames_to_bag.py`) must build into exactly the deltas its frame
//! folder builds into; a damaged bag is a clear error, not a panic.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{assert_ok, cogctl, render_run, repo};

// `scripts/frames_to_bag.py FRAMES OUT ARGS`.
fn write_bag(frames: &Path, out: &Path, args: &[&str]) {
    let run = Command::new("python3")
        .arg(repo().join("scripts/frames_to_bag.py"))
        .arg(frames)
        .arg(out)
        .args(args)
        .output()
        .expect("python3 runs (scripts/test-setup installs rosbags and pillow)");
    assert_ok(&run);
}

// The delta files `cogctl build RUN --out DIR/NAME.json --every 48` writes,
// in order, with their content.
fn build(run: &[&str], dir: &Path, name: &str) -> Vec<(PathBuf, String)> {
    let out_file = dir.join(format!("{name}.json"));
    let mut args = vec!["build"];
    args.extend(run);
    args.extend(["--out", out_file.to_str().unwrap(), "--every", "48"]);
    assert_ok(&cogctl(&args));
    (1..=4)
        .map(|k| {
            let p = dir.join(format!("{name}.{k:04}.json"));
            let text =
                std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, text)
        })
        .collect()
}

fn same_deltas(folder: &[(PathBuf, String)], bag: &[(PathBuf, String)]) {
    for ((a, x), (b, y)) in folder.iter().zip(bag) {
        assert!(x == y, "{} and {} differ", a.display(), b.display());
    }
}

/// Two houses, each written as an MCAP bag (depth as 16UC1 in one, 32FC1
/// metres in the other), and one also in sqlite3 storage, with its pose
/// through a /tf and /tf_static tree, and from odometry: every bag builds
/// into the folder's deltas, byte for byte.
#[test]
fn rendered_runs_build_the_same_from_their_folder_and_from_a_rosbags_bag() {
    let dir = tempfile::tempdir().unwrap();
    for (seed, robot, depth) in [("3", "0", "16UC1"), ("5", "1", "32FC1")] {
        let frames = dir.path().join(format!("f{seed}"));
        render_run(&frames, seed, robot);
        let folder = build(
            &[frames.to_str().unwrap()],
            dir.path(),
            &format!("folder{seed}"),
        );
        let last: serde_json::Value = serde_json::from_str(&folder[3].1).unwrap();
        let nodes = last["nodes"].as_array().unwrap().len();
        assert!(nodes >= 10, "house {seed}: {nodes} nodes in the last delta");

        let bag = dir.path().join(format!("bag{seed}"));
        write_bag(&frames, &bag, &["--depth-encoding", depth]);
        // The folder (its metadata.yaml), and the .mcap file alone.
        let from_folder = build(
            &["--bag", bag.to_str().unwrap()],
            dir.path(),
            &format!("bag{seed}"),
        );
        same_deltas(&folder, &from_folder);
        let file = bag.join(format!("bag{seed}.mcap"));
        let from_file = build(
            &["--bag", file.to_str().unwrap()],
            dir.path(),
            &format!("mcap{seed}"),
        );
        same_deltas(&folder, &from_file);

        if seed == "3" {
            let db3 = dir.path().join("db3");
            write_bag(&frames, &db3, &["--storage", "sqlite3"]);
            let from_db3 = build(&["--bag", db3.to_str().unwrap()], dir.path(), "db3");
            same_deltas(&folder, &from_db3);
            // The pose through a tree (map → base_link on /tf, base_link →
            // camera_optical fixed on /tf_static), and from odometry.
            let chain = dir.path().join("chain");
            write_bag(&frames, &chain, &["--poses", "tf-chain"]);
            let from_chain = build(&["--bag", chain.to_str().unwrap()], dir.path(), "chain");
            same_deltas(&folder, &from_chain);
            let odom = dir.path().join("odom");
            write_bag(&frames, &odom, &["--poses", "odometry"]);
            let bag = odom.to_str().unwrap();
            let from_odom = build(
                &["--bag", bag, "--odometry-topic", "/odom"],
                dir.path(),
                "odom",
            );
            same_deltas(&folder, &from_odom);
        }
    }
}

/// `cogctl agent --bag` streams a bag's run to the service: the robot's
/// graph there is the one its folder's deltas make.
#[test]
fn an_agent_streams_a_bag_into_the_service() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("f");
    render_run(&frames, "6", "0");
    let folder = build(&[frames.to_str().unwrap()], dir.path(), "folder");
    let mut graph =
        cograph_core::graph::CoGraph::new(cograph_core::graph::RobotName::new("robot").unwrap());
    for (_, json) in &folder {
        let d: cograph_core::wire::JsonDelta = serde_json::from_str(json).unwrap();
        graph.apply(&d.into_delta(None).unwrap()).unwrap();
    }
    let bag = dir.path().join("bag");
    write_bag(&frames, &bag, &[]);

    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.path().join("s.db"),
        cograph_server::ServiceConfig::default(),
    ));
    let url = server.client.base().to_owned();
    let out = cogctl(&[
        "agent",
        "--bag",
        bag.to_str().unwrap(),
        "--robot",
        "robot",
        "--every",
        "48",
        "--server",
        &url,
    ]);
    assert_ok(&out);
    let robots = rt.block_on(server.client.robots()).unwrap();
    assert_eq!(robots.robots[0].version, 4);
    assert_eq!(robots.robots[0].nodes, graph.nodes().len());
    rt.block_on(server.stop());
}

/// Frames whose FO image is missing are skipped and counted; the rest
/// build.
#[test]
fn frames_without_an_fo_image_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("f");
    render_run(&frames, "3", "0");
    let bag = dir.path().join("bag");
    write_bag(&frames, &bag, &["--drop-fo-every", "10"]);
    let out_file = dir.path().join("d.json");
    let out = cogctl(&[
        "build",
        "--bag",
        bag.to_str().unwrap(),
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert_ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    // Frames 0, 10, ..., 190 of 192.
    assert!(err.contains("172 frames from 192 depth images; skipped: 20 without an FO image, 0 without features, 0 without a pose"), "{err}");
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
    assert!(d["nodes"].as_array().unwrap().len() >= 10, "{d}");
}

// The error of `cogctl build --bag BAG ARGS`, which must fail.
fn refusal(bag: &Path, args: &[&str]) -> String {
    let out_file = bag.with_extension("out.json");
    let mut all = vec![
        "build",
        "--bag",
        bag.to_str().unwrap(),
        "--out",
        out_file.to_str().unwrap(),
    ];
    all.extend(args);
    let out = cogctl(&all);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{bag:?} {args:?} was read");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out_file.exists(), "a refused bag wrote deltas");
    err
}

/// A truncated bag, an FO image in the wrong encoding, a topic the bag
/// lacks and a camera frame no transform reaches are refused, each saying
/// what is wrong.
#[test]
fn a_damaged_bag_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("f");
    render_run(&frames, "4", "0");
    let bag = dir.path().join("bag");
    write_bag(&frames, &bag, &[]);
    let mcap = std::fs::read(bag.join("bag.mcap")).unwrap();

    let truncated = dir.path().join("truncated.mcap");
    std::fs::write(&truncated, &mcap[..mcap.len() / 2]).unwrap();
    let err = refusal(&truncated, &[]);
    assert!(err.contains("the bag is damaged after"), "{err}");
    assert!(err.contains("truncated.mcap"), "{err}");

    let not_a_bag = dir.path().join("noise.mcap");
    std::fs::write(&not_a_bag, &mcap[1000..200_000]).unwrap();
    let err = refusal(&not_a_bag, &[]);
    assert!(err.contains("the bag is damaged after 0 messages"), "{err}");

    let bgr = dir.path().join("bgr");
    write_bag(&frames, &bgr, &["--fo-encoding", "bgr8"]);
    let err = refusal(&bgr, &[]);
    assert!(
        err.contains(r#"/cograph/fo: image encoding "bgr8", expected rgb8"#),
        "{err}"
    );

    let err = refusal(&bag, &["--features-topic", "/segmenter/features"]);
    assert!(
        err.contains("no messages on /segmenter/features (the features)"),
        "{err}"
    );
    // It lists what the bag has, with types and counts.
    assert!(
        err.contains("/cograph/features (cograph_msgs/msg/InstanceFeatures, 192)"),
        "{err}"
    );

    let err = refusal(&bag, &["--camera-frame", "camera_link"]);
    assert!(
        err.contains(r#"no transforms join the camera frame "camera_link" to the map frame "map""#),
        "{err}"
    );

    let err = refusal(&bag, &["--depth-topic", "/cograph/fo"]);
    assert!(
        err.contains(r#"image encoding "rgb8", expected 16UC1, mono16, 32FC1"#),
        "{err}"
    );
}
