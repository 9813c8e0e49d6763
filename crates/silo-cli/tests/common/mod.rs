//! Helpers shared by the `silo` binary's integration tests (each test file has `mod common;`).
#![allow(dead_code)] // each test file uses its own subset

use std::path::PathBuf;
use std::process::Command;

/// The repository root, where the binary runs (so `examples/…` and `std/…` resolve).
pub const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// Runs the `silo` binary in [`ROOT`] with `CI=1` (plain progress lines, no bars): (exit code,
/// stdout, stderr).
pub fn silo(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args(args)
        .current_dir(ROOT)
        .env("CI", "1")
        .output()
        .expect("run silo");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A fresh, empty folder in the temporary directory, unique to this test binary, process and
/// `name`.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "silo-{}-{}-{name}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
