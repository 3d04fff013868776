//! One module per parser of outside data; each exports its [`crate::harness::Target`].

pub mod bench_log;
pub mod compose;
pub mod config;
pub mod mcap;
pub mod wt931;

use crate::harness::Target;

/// Every target, in the order the tests and `tools/fuzz` list them.
pub const ALL: [&Target; 5] = [
    &mcap::TARGET,
    &bench_log::TARGET,
    &config::TARGET,
    &compose::TARGET,
    &wt931::TARGET,
];
