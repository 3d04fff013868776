//! One test per fuzz target: replay `corpus/<target>/` and `crashes/<target>/`, then fuzz for
//! `FRSBA_FUZZ_SECONDS` (default 4 s), in a child process; fail with the crash files.

use std::path::Path;

use frsba_fuzz::harness::run_test;
use frsba_fuzz::targets;

#[test]
fn mcap() {
    run_test(
        &targets::mcap::TARGET,
        Path::new(env!("CARGO_TARGET_TMPDIR")),
    );
}

#[test]
fn bench_log() {
    run_test(
        &targets::bench_log::TARGET,
        Path::new(env!("CARGO_TARGET_TMPDIR")),
    );
}

#[test]
fn config() {
    run_test(
        &targets::config::TARGET,
        Path::new(env!("CARGO_TARGET_TMPDIR")),
    );
}

#[test]
fn compose() {
    run_test(
        &targets::compose::TARGET,
        Path::new(env!("CARGO_TARGET_TMPDIR")),
    );
}

#[test]
fn wt931() {
    run_test(
        &targets::wt931::TARGET,
        Path::new(env!("CARGO_TARGET_TMPDIR")),
    );
}
