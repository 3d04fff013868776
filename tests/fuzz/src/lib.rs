//! Fuzzing of every parser of outside data, on stable Rust, under `cargo test`.
//!
//! Why not cargo-fuzz: libFuzzer needs a nightly toolchain, and only stable exists here and in
//! CI. So this is a mutation fuzzer of our own ([`harness`]): seeded and time-bounded, with
//! byte-level damage ([`mutate`]) and structure-aware mutators per target ([`targets`]), a
//! coverage proxy (distinct outcome signatures) that grows the corpus, every target run in a
//! child process so that aborts and hangs are caught too, and every crash input kept in
//! `crashes/<target>/` and replayed by every later run. `README.md` says how to run it longer.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod harness;
pub mod mutate;
pub mod rng;
pub mod targets;
