//! `cogctl view` speaks the Foxglove WebSocket protocol: a client written
//! from the protocol's specification (`tests/foxglove_client.py`, Python
//! `websockets` and `protobuf`) subscribes and decodes a scene that matches
//! `GET /v1/map`, before and after a robot joins, plus the robots' frames
//! and a standing query's hits.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use cograph_core::wire::JsonDelta;
use cograph_core::wire::api::MapView;
use serde_json::Value;

use common::repo;

// Kills the child when the test ends, however it ends.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

// The child's stdout lines, as they come.
fn lines(child: &mut Child) -> mpsc::Receiver<String> {
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn num(v: &Value) -> f32 {
    v.as_f64().unwrap_or(0.0) as f32
}

fn xyz(v: &Value) -> [f32; 3] {
    [num(&v["x"]), num(&v["y"]), num(&v["z"])]
}

// Why the decoded scene is not `map` (None: it is).
fn mismatch(scene: &Value, map: &MapView) -> Option<String> {
    let scene = scene.as_object()?;
    if scene.len() != map.nodes.len() + 1 {
        return Some(format!(
            "{} entities for {} nodes and the edges",
            scene.len(),
            map.nodes.len()
        ));
    }
    for n in &map.nodes {
        let Some(e) = scene.get(&format!("node/{}", n.id)) else {
            return Some(format!("no entity for node {}", n.id));
        };
        let cube = &e["cubes"][0];
        if xyz(&cube["pose"]["position"]) != n.position || xyz(&cube["size"]) != n.size {
            return Some(format!(
                "node {}: box {cube}, map {:?} {:?}",
                n.id, n.position, n.size
            ));
        }
        if e["texts"][0]["text"] != n.label.as_str() || e["frame_id"] != "map" {
            return Some(format!("node {}: {e}", n.id));
        }
    }
    let points = scene["edges"]["lines"][0]["points"]
        .as_array()
        .map_or(0, Vec::len);
    (points != 2 * map.edges.len())
        .then(|| format!("{points} edge points for {} edges", map.edges.len()))
}

// What the viewer printed so far, and what it prints next.
struct Feed {
    rx: mpsc::Receiver<String>,
    seen: Vec<Value>,
}

impl Feed {
    // A message on `topic` that `ok` accepts, among those seen or still to
    // come; why the last one was not, on failure.
    fn wait_for(&mut self, topic: &str, ok: impl Fn(&Value) -> Option<String>) -> Value {
        let end = Instant::now() + Duration::from_secs(30);
        let mut last = String::from("nothing");
        let mut i = 0;
        loop {
            while let Some(v) = self.seen.get(i) {
                i += 1;
                if v["topic"] == topic {
                    match ok(v) {
                        None => return v.clone(),
                        Some(why) => last = why,
                    }
                }
            }
            let left = end.checked_duration_since(Instant::now());
            let Some(line) = left.and_then(|l| self.rx.recv_timeout(l).ok()) else {
                panic!("no acceptable message on {topic}: {last}");
            };
            self.seen.push(serde_json::from_str(&line).unwrap());
        }
    }
}

// A runtime and a real server over a fresh database in `dir`.
fn serve(dir: &std::path::Path) -> (tokio::runtime::Runtime, cograph_tests::TestServer) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.join("s.db"),
        cograph_server::ServiceConfig::default(),
    ));
    (rt, server)
}

// `robot`'s frame among a decoded FrameTransforms message's.
fn frame_of(tf: &Value, robot: &str) -> Value {
    tf["message"]["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["child_frame_id"] == robot)
        .unwrap_or_else(|| panic!("no frame of {robot} in {tf}"))
        .clone()
}

fn example(name: &str) -> JsonDelta {
    let text = std::fs::read_to_string(repo().join("data/examples").join(name)).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_foxglove_client_sees_the_team_map_its_frames_and_query_hits() {
    let dir = tempfile::tempdir().unwrap();
    let (rt, server) = serve(dir.path());
    let client = &server.client;
    rt.block_on(client.push_json("robot_a", &example("robot_a_delta1.json")))
        .unwrap();

    let mut view = Killed(
        Command::new(env!("CARGO_BIN_EXE_cogctl"))
            .args([
                "view",
                "--port",
                "0",
                "--query",
                "chair",
                "-k",
                "2",
                "--server",
                client.base(),
            ])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let first = lines(&mut view.0)
        .recv_timeout(Duration::from_secs(30))
        .expect("view prints its address");
    let url = first
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap_or_else(|| panic!("no address in {first:?}"))
        .to_owned();
    let mut viewer = Killed(
        Command::new("python3")
            .arg(repo().join("clients/cogctl/tests/foxglove_client.py"))
            .args([
                &url,
                "/cograph/map",
                "/tf",
                "/cograph/hits",
                "--seconds",
                "60",
            ])
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 runs (scripts/test-setup installs websockets and protobuf)"),
    );
    let mut feed = Feed {
        rx: lines(&mut viewer.0),
        seen: Vec::new(),
    };

    // The whole map on subscribing.
    let map = rt.block_on(client.map(false)).unwrap();
    assert!(map.nodes.len() >= 5, "{map:?}");
    feed.wait_for("/cograph/map", |v| mismatch(&v["scene"], &map));
    feed.wait_for("/tf", |v| {
        let t = &v["message"]["transforms"];
        (t.as_array().map_or(0, Vec::len) != 1
            || t[0]["child_frame_id"] != "robot_a"
            || t[0]["parent_frame_id"] != "map")
            .then(|| t.to_string())
    });
    feed.wait_for("/cograph/hits", |v| {
        let hits = v["scene"].as_object().map_or(0, |s| s.len());
        let label = v["scene"]["hit/chair/1"]["texts"][0]["text"]
            .as_str()
            .unwrap_or("");
        (hits != 2 || !label.starts_with("chair #1")).then(|| v["scene"].to_string())
    });

    // robot_b joins: the scene follows, and its frame appears where the
    // service aligned it.
    rt.block_on(client.push_json("robot_b", &example("robot_b_delta1.json")))
        .unwrap();
    let map = rt.block_on(client.map(false)).unwrap();
    feed.wait_for("/cograph/map", |v| mismatch(&v["scene"], &map));
    let robots = rt.block_on(client.robots()).unwrap();
    let b = robots.robots.iter().find(|r| r.robot == "robot_b").unwrap();
    let t = b.alignment.translation.expect("robot_b is aligned");
    let tf = feed.wait_for("/tf", |v| {
        let n = v["message"]["transforms"].as_array().map_or(0, Vec::len);
        (n != 2).then(|| v.to_string())
    });
    let frame = frame_of(&tf, "robot_b");
    assert_eq!(xyz(&frame["translation"]), t);
    let yaw = 2.0 * num(&frame["rotation"]["z"]).atan2(num(&frame["rotation"]["w"]));
    assert!((yaw - b.alignment.yaw.unwrap()).abs() < 1e-5, "{frame}");
    rt.block_on(server.stop());
}

// `tests/mcap_reader.py FILE`: the file's messages as the mcap project's
// readers decode them.
fn read_mcap(file: &std::path::Path) -> Vec<Value> {
    let out = Command::new("python3")
        .arg(repo().join("clients/cogctl/tests/mcap_reader.py"))
        .arg(file)
        .output()
        .expect("python3 runs (scripts/test-setup installs mcap and its decoders)");
    common::assert_ok(&out);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

// Why the RViz markers are not `map` (None: they are).
fn markers_mismatch(markers: &Value, map: &MapView) -> Option<String> {
    let markers = markers.as_array()?;
    let of = |ns: &'static str| markers.iter().filter(move |m| m["ns"] == ns);
    if markers.first().map(|m| &m["action"]) != Some(&Value::from(3)) {
        return Some("the first marker is not a DELETEALL".into());
    }
    let cubes: Vec<&Value> = of("nodes").collect();
    if cubes.len() != map.nodes.len() {
        return Some(format!(
            "{} cubes for {} nodes",
            cubes.len(),
            map.nodes.len()
        ));
    }
    for (n, (cube, label)) in map.nodes.iter().zip(cubes.iter().zip(of("labels"))) {
        if xyz(&cube["pose"]["position"]) != n.position
            || xyz(&cube["scale"]) != n.size
            || cube["type"] != 1
        {
            return Some(format!("node {}: {cube}", n.id));
        }
        if label["text"] != n.label.as_str()
            || label["type"] != 9
            || label["header"]["frame_id"] != "map"
        {
            return Some(format!("node {}: {label}", n.id));
        }
    }
    let points = of("edges").next()?["points"].as_array()?.len();
    (points != 2 * map.edges.len())
        .then(|| format!("{points} edge points for {} edges", map.edges.len()))
}

/// `cogctl export --format mcap` writes every recorded change: read back by
/// the mcap project's Python readers, the Foxglove scene and the RViz
/// markers at each change equal `/v1/map` as it was then, and the robots'
/// frames follow their alignments; `--at` stops at that time.
#[test]
fn the_mcap_export_replays_every_change_of_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let (rt, server) = serve(dir.path());
    let client = &server.client;
    let mut maps = Vec::new();
    for (robot, file) in [
        ("robot_a", "robot_a_delta1.json"),
        ("robot_b", "robot_b_delta1.json"),
    ] {
        std::thread::sleep(Duration::from_millis(5));
        rt.block_on(client.push_json(robot, &example(file)))
            .unwrap();
        maps.push(rt.block_on(client.map(false)).unwrap());
    }
    let file = dir.path().join("history.mcap");
    let out = common::cogctl(&[
        "export",
        file.to_str().unwrap(),
        "--format",
        "mcap",
        "--server",
        client.base(),
    ]);
    common::assert_ok(&out);
    let messages = read_mcap(&file);
    let on = |topic: &str| {
        messages
            .iter()
            .filter(move |m| m["topic"] == topic)
            .collect::<Vec<_>>()
    };
    let history = rt.block_on(client.map_history()).unwrap();
    let (scenes, frames, markers) = (on("/cograph/map"), on("/tf"), on("/cograph/markers"));
    assert_eq!(scenes.len(), 2);
    for (i, map) in maps.iter().enumerate() {
        if let Some(why) = mismatch(&scenes[i]["scene"], map) {
            panic!("change {i}: {why}");
        }
        if let Some(why) = markers_mismatch(&markers[i]["message"]["markers"], map) {
            panic!("change {i}: {why}");
        }
        let at = cograph_core::wire::parse_time(&history.changes[i].at).unwrap();
        let nanos = at.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64;
        for m in [scenes[i], frames[i], markers[i]] {
            assert_eq!(m["log_time"], nanos, "{}", m["topic"]);
        }
        assert_eq!(
            frames[i]["message"]["transforms"]
                .as_array()
                .map_or(0, Vec::len),
            i + 1
        );
    }
    // robot_b's frame where the service aligned it.
    let robots = rt.block_on(client.robots()).unwrap();
    let b = robots.robots.iter().find(|r| r.robot == "robot_b").unwrap();
    let frame = frame_of(frames[1], "robot_b");
    assert_eq!(xyz(&frame["translation"]), b.alignment.translation.unwrap());

    // Up to the first change only.
    let early = dir.path().join("early.mcap");
    let out = common::cogctl(&[
        "export",
        early.to_str().unwrap(),
        "--format",
        "mcap",
        "--at",
        &history.changes[0].at,
        "--server",
        client.base(),
    ]);
    common::assert_ok(&out);
    let first = read_mcap(&early);
    assert_eq!(
        first
            .iter()
            .filter(|m| m["topic"] == "/cograph/map")
            .count(),
        1
    );
    rt.block_on(server.stop());
}
