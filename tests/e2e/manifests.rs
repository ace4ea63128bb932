//! The stated MSRV is true: every crate carries the workspace's
//! `rust-version`, and no dependency in the lock file needs a newer Rust.
//! The robot-side `cogctl` (without its default `full` feature) links none
//! of the server's stack.

use std::process::Command;

// "1.94" and "1.94.0" are the same version.
fn version(s: &str) -> [u64; 3] {
    let mut v = [0; 3];
    for (slot, part) in v.iter_mut().zip(s.split('.')) {
        *slot = part.parse().unwrap_or(0);
    }
    v
}

// The workspace's root.
const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

// What `cargo ARGS` printed in the workspace, once it succeeded.
fn cargo(args: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

#[test]
fn every_crate_states_an_msrv_its_dependencies_allow() {
    let out = cargo(&["metadata", "--format-version", "1", "--locked"]);
    let meta: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let members: Vec<&str> = meta["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m.as_str())
        .collect();
    let packages = meta["packages"].as_array().unwrap();
    let stated = |p: &serde_json::Value| p["rust_version"].as_str().map(version);
    let ours: Vec<_> = packages
        .iter()
        .filter(|p| members.contains(&p["id"].as_str().unwrap_or("")))
        .collect();
    assert_eq!(ours.len(), members.len());
    let msrv = stated(ours[0]).expect("the workspace states a rust-version");
    for p in &ours {
        assert_eq!(stated(p).as_ref(), Some(&msrv), "{} differs", p["name"]);
    }
    for p in packages {
        if let Some(needs) = stated(p) {
            assert!(
                needs <= msrv,
                "{} {} needs Rust {needs:?}, more than the stated {msrv:?}",
                p["name"],
                p["version"]
            );
        }
    }
    // The fuzz crate is its own workspace; it states the same version.
    let fuzz = std::fs::read_to_string(format!("{ROOT}/fuzz/Cargo.toml")).unwrap();
    let line = fuzz
        .lines()
        .find_map(|l| l.strip_prefix("rust-version = "))
        .expect("fuzz states a rust-version");
    assert_eq!(version(line.trim_matches('"')), msrv);
}

// The crates `cogctl` links (normal dependencies, itself included) with
// `args` (features), by name.
fn linked(args: &[&str]) -> std::collections::BTreeSet<String> {
    let mut tree = vec![
        "tree",
        "--locked",
        "--offline",
        "-p",
        "cogctl",
        "-e",
        "normal",
    ];
    tree.extend(["--prefix", "none", "--format", "{p}"]);
    tree.extend(args);
    String::from_utf8_lossy(&cargo(&tree))
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_robot_side_cogctl_links_no_server_database_grpc_or_ml_framework() {
    let lean = linked(&["--no-default-features"]);
    let full = linked(&[]);
    let server_side = [
        "cograph-server",
        "sqlx",
        "axum",
        "tonic",
        "candle-core",
        "candle-nn",
        // The .db3 bag reader: the robot side reads MCAP bags only.
        "rusqlite",
    ];
    for name in server_side {
        assert!(
            full.contains(name),
            "the full cogctl no longer links {name}: update this test"
        );
        assert!(!lean.contains(name), "the robot-side cogctl links {name}");
    }
    for name in ["cograph-robot", "cograph-core", "cograph-client", "reqwest"] {
        assert!(lean.contains(name), "the robot-side cogctl lacks {name}");
    }
    eprintln!(
        "cogctl links {} crates, the robot-side build {}",
        full.len(),
        lean.len()
    );
}
