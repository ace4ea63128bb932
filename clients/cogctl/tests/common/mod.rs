//! What the cogctl test binaries share: the binary run as a user runs it.

#![allow(dead_code)] // Each test binary uses its own part.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository's root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// cogctl with `args`, run from the repository's root.
pub fn cogctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cogctl"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("cogctl runs")
}

/// That the command succeeded, with its stderr when it did not.
pub fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A rendered run of house `seed`, robot `index`, at 320 × 240, into `dir`.
pub fn render_run(dir: &Path, seed: &str, index: &str) {
    let out = cogctl(&[
        "frames",
        "render",
        "--seed",
        seed,
        "--robot-index",
        index,
        "--width",
        "320",
        "--height",
        "240",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_ok(&out);
}
