//! The node suite end to end, through the topics only: each test starts the
//! node executables as separate processes on its own DDS domain (so tests
//! running side by side never hear each other) and stops them with SIGINT.

#[path = "../common/mod.rs"]
mod common;

use common::*;
use pqm_nodes::counters::Counter;
use std::path::Path;
use std::time::{Duration, Instant};

mod camera;
mod clock;
mod cyclone;
mod lanes;
mod learn;
mod multitask;
mod params;

/// Success rate of the last `n` test episodes in a sim's stats file.
fn test_success(stats: &Path, n: usize) -> (usize, f64) {
    let text = std::fs::read_to_string(stats).unwrap_or_default();
    let tests: Vec<bool> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1) == Some(&"1")).then(|| f.get(2) == Some(&"1"))
        })
        .collect();
    let last = &tests[tests.len().saturating_sub(n)..];
    let rate = last.iter().filter(|&&s| s).count() as f64 / last.len().max(1) as f64;
    (tests.len(), rate)
}

/// Success rate of the first `n` test episodes.
fn test_success_first(stats: &Path, n: usize) -> (usize, f64) {
    let text = std::fs::read_to_string(stats).unwrap_or_default();
    let tests: Vec<bool> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1) == Some(&"1")).then(|| f.get(2) == Some(&"1"))
        })
        .take(n)
        .collect();
    let rate = tests.iter().filter(|&&s| s).count() as f64 / tests.len().max(1) as f64;
    (tests.len(), rate)
}

/// Small networks so that the suite learns within a CI budget.
const SMALL: [&str; 6] = [
    "-p",
    "hidden:=[128, 128, 128]",
    "-p",
    "aimer_hidden:=[128, 128]",
    "-p",
    "env:=fetch-reach",
];

/// The test binaries' domain ranges do not overlap, stay below 102 (RTPS
/// ports of higher domains are ephemeral ones) and miss the default domain
/// and those of the CLI tests and the benchmark.
#[test]
fn each_test_binary_has_domain_ids_of_its_own() {
    let binaries = ["compose", "suite", "reliability", "security", "two_hosts"];
    let mut ids: Vec<u16> = binaries
        .iter()
        .flat_map(|b| {
            let base = domain_range(b);
            base..base + DOMAINS_PER_BINARY
        })
        .collect();
    let n = ids.len();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), n, "overlapping ranges");
    assert!(
        ids.iter()
            .all(|&d| d > 0 && d < 102 && !(85..=88).contains(&d) && d != 91 && d != 97),
        "{ids:?}"
    );
    let (a, b) = (domain_id(), domain_id());
    assert_ne!(a, b);
    assert!((domain_range("suite")..domain_range("suite") + DOMAINS_PER_BINARY).contains(&a));
}
