//! Running a service loop in a test, in-process: the loop runs on a thread over iceoryx2's local
//! service type (`iceoryx2::service::local::Service`, no shared memory, no other process) and
//! the test talks to it through a bus of its own, as the neighbouring services would.

use core::time::Duration;
use std::time::Instant;

use frsba_wire::{Bus, EpisodeKind, EpisodeSample, SourceId, StopHandle};

use crate::PipelineError;
use crate::convert::header;

/// iceoryx2's in-process transport.
pub type Local = iceoryx2::service::local::Service;

/// The configuration of the repository (`config/`), as the services load it.
pub fn repository_configs() -> frsba_stages::ConfigSet {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    match frsba_stages::ConfigSet::load(&dir, None) {
        Ok(c) => c,
        Err(e) => panic!("config/: {e}"),
    }
}

/// The test's own bus in `domain` (node `test`), whose ports stand in for the loop's neighbours.
pub fn test_bus(domain: &str) -> Bus<Local> {
    match Bus::<Local>::new(domain, "test") {
        Ok(b) => b,
        Err(e) => panic!("test bus: {e}"),
    }
}

/// Run `service` (a loop joined to `domain` as node `name`) on a scoped thread while `test`
/// runs on this one (with ports of a [`test_bus`]); the loop is stopped when `test` returns —
/// also when it panics — and its result is returned beside `test`'s. Ports the caller made
/// outside `test` outlive the loop: what it sent last (a driver's closing schedule) is there.
pub fn with_loop<T>(
    domain: &str,
    name: &str,
    service: impl FnOnce(&Bus<Local>) -> Result<(), PipelineError> + Send,
    test: impl FnOnce() -> T,
) -> (T, Result<(), PipelineError>) {
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::channel::<StopHandle>();
        let handle = scope.spawn(move || -> Result<(), PipelineError> {
            let own = Bus::<Local>::new(domain, name)?;
            let _ = tx.send(own.stop_handle());
            service(&own)
        });
        // A loop that failed before its bus existed sends no handle.
        let stop = rx.recv().ok();
        /// Stops the loop however the test ends (a panic included), so the scope can join it.
        struct StopOnDrop(Option<StopHandle>);
        impl Drop for StopOnDrop {
            fn drop(&mut self) {
                if let Some(s) = &self.0 {
                    s.stop();
                }
            }
        }
        let guard = StopOnDrop(stop);
        let out = test();
        drop(guard);
        let result = match handle.join() {
            Ok(r) => r,
            Err(p) => std::panic::resume_unwind(p),
        };
        (out, result)
    })
}

/// Poll `f` until it yields, for at most `timeout`; None when it never did.
pub fn poll<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if start.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A lockstep episode `id` of `kind` with `n` samples and seed 1.
pub fn episode(id: u64, kind: EpisodeKind, n: u64) -> EpisodeSample {
    EpisodeSample {
        header: header(0, id, 200.0, SourceId::Orchestrator),
        seed: 1,
        n_samples: n,
        kind: kind.into(),
        ..EpisodeSample::default()
    }
}

/// How long a test waits for a loop's answer.
pub const WAIT: Duration = Duration::from_secs(10);

/// The first answer of a loop that may not have subscribed yet: `send` (the episode's publisher
/// looks for new subscribers first, so a late loop gets the episode) until `receive` yields,
/// for at most [`WAIT`]. A loop answers a repeated input again, so the repeats are harmless.
pub fn first_answer<T>(
    episodes: &frsba_wire::Outbox<Local, EpisodeSample>,
    mut send: impl FnMut(),
    mut receive: impl FnMut() -> Option<T>,
) -> T {
    let answer = poll(WAIT, || {
        if let Err(e) = episodes.update_connections() {
            panic!("episode publisher: {e}");
        }
        send();
        std::thread::sleep(Duration::from_millis(20));
        receive()
    });
    match answer {
        Some(a) => a,
        None => panic!("the loop never answered"),
    }
}
