//! The stated MSRV is true: every crate carries the workspace's
//! `rust-version`, and no dependency in the lock file needs a newer Rust.

use std::process::Command;

// "1.94" and "1.94.0" are the same version.
fn version(s: &str) -> [u64; 3] {
    let mut v = [0; 3];
    for (slot, part) in v.iter_mut().zip(s.split('.')) {
        *slot = part.parse().unwrap_or(0);
    }
    v
}

#[test]
fn every_crate_states_an_msrv_its_dependencies_allow() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--locked"])
        .current_dir(root)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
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
    let fuzz = std::fs::read_to_string(format!("{root}/fuzz/Cargo.toml")).unwrap();
    let line = fuzz
        .lines()
        .find_map(|l| l.strip_prefix("rust-version = "))
        .expect("fuzz states a rust-version");
    assert_eq!(version(line.trim_matches('"')), msrv);
}
