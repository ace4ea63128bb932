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

fn example(name: &str) -> JsonDelta {
    let text = std::fs::read_to_string(repo().join("data/examples").join(name)).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_foxglove_client_sees_the_team_map_its_frames_and_query_hits() {
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(cograph_tests::TestServer::start(
        &dir.path().join("s.db"),
        cograph_server::ServiceConfig::default(),
    ));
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
    let frame = tf["message"]["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["child_frame_id"] == "robot_b")
        .unwrap();
    assert_eq!(xyz(&frame["translation"]), t);
    let yaw = 2.0 * num(&frame["rotation"]["z"]).atan2(num(&frame["rotation"]["w"]));
    assert!((yaw - b.alignment.yaw.unwrap()).abs() < 1e-5, "{frame}");
    rt.block_on(server.stop());
}
