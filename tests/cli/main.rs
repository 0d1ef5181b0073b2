//! End-to-end tests of the `pqm` command: outputs, help, and bad input.

use std::path::Path;
use std::process::{Command, Output};

mod compare;
mod help_and_errors;
mod render;
mod replay;
mod train;

fn pqm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pqm"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run pqm")
}

fn ok(args: &[&str]) -> String {
    let out = pqm(args);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "pqm {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn fails(args: &[&str]) -> String {
    let out = pqm(args);
    assert!(!out.status.success(), "pqm {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n"))
        .unwrap_or(false)
}
