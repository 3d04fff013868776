//! The floor of a lockstep chain: a bare two-process publish + doorbell hop, measured with the
//! same ports the services use (`frsba bench --ipc-hop`).

use core::time::Duration;
use std::time::Instant;

use frsba_wire::{Bus, Header, MeasurementSample};
use iceoryx2::service::Service;

use crate::PipelineError;

const PING: &str = "frsba/bench/ping";
const PONG: &str = "frsba/bench/pong";

/// The echo side: answer every ping with a pong until terminated.
pub fn pong<S: Service>(bus: &Bus<S>) -> Result<(), PipelineError> {
    let inbox = bus.inbox::<MeasurementSample>(PING)?;
    let outbox = bus.outbox::<MeasurementSample>(PONG, &["bench-ping"])?;
    let doorbell = bus.doorbell("bench-pong")?;
    frsba_wire::say_stdout!("ready");
    loop {
        if !doorbell.wait(Duration::from_millis(100))? && bus.termination_requested() {
            return Ok(());
        }
        while let Some(s) = inbox.receive()? {
            outbox.send(s)?;
        }
    }
}

/// One-way hop latencies (half a round trip), in µs, sorted.
pub fn ping<S: Service>(bus: &Bus<S>, rounds: usize) -> Result<Vec<f64>, PipelineError> {
    let outbox = bus.outbox::<MeasurementSample>(PING, &["bench-pong"])?;
    let inbox = bus.inbox::<MeasurementSample>(PONG)?;
    let doorbell = bus.doorbell("bench-ping")?;
    let mut hops = Vec::with_capacity(rounds);
    for k in 0..rounds as u64 + 100 {
        let started = Instant::now();
        outbox.send(MeasurementSample {
            header: Header {
                seq: k,
                ..Header::default()
            },
            ..MeasurementSample::default()
        })?;
        loop {
            if let Some(s) = inbox.receive()?
                && s.header.seq == k
            {
                break;
            }
            if !doorbell.wait(Duration::from_secs(5))? {
                return Err(PipelineError::NoPong { seq: k });
            }
        }
        // The first 100 rounds warm up caches and page tables.
        if k >= 100 {
            hops.push(started.elapsed().as_secs_f64() * 1e6 / 2.0);
        }
    }
    hops.sort_by(f64::total_cmp);
    Ok(hops)
}

/// The real-time baseline: a 200 Hz timer loop (sleeps on CLOCK_MONOTONIC between ticks) that
/// drives `round_trips` ping-pong round trips (2 hops each) per period against [`pong`].
/// Returns (per-period latency from tick to the last pong, µs; periods missed: the chain was not
/// done before the next tick).
pub fn paced_chain<S: Service>(
    bus: &Bus<S>,
    periods: u64,
    round_trips: u64,
    period_ns: u64,
) -> Result<(Vec<f64>, u64), PipelineError> {
    let outbox = bus.outbox::<MeasurementSample>(PING, &["bench-pong"])?;
    let inbox = bus.inbox::<MeasurementSample>(PONG)?;
    let doorbell = bus.doorbell("bench-ping")?;
    let start = frsba_wire::monotonic_ns() + 50_000_000;
    let mut latencies = Vec::with_capacity(periods as usize);
    let mut misses = 0;
    let mut seq = 0u64;
    let mut k = 0u64;
    while k < periods {
        let tick = start + k * period_ns;
        while frsba_wire::monotonic_ns() < tick {
            std::thread::sleep(Duration::from_nanos(tick - frsba_wire::monotonic_ns()));
        }
        for _ in 0..round_trips {
            seq += 1;
            outbox.send(MeasurementSample {
                header: Header {
                    seq,
                    ..Header::default()
                },
                ..MeasurementSample::default()
            })?;
            loop {
                if let Some(s) = inbox.receive()?
                    && s.header.seq == seq
                {
                    break;
                }
                if !doorbell.wait(Duration::from_secs(5))? {
                    return Err(PipelineError::NoPong { seq });
                }
            }
        }
        let done = frsba_wire::monotonic_ns();
        latencies.push(done.saturating_sub(tick) as f64 / 1e3);
        // Ticks that passed while the chain ran are missed periods, as in the pipeline.
        let next = (done - start) / period_ns + 1;
        misses += next.saturating_sub(k + 1);
        k = next.max(k + 1);
    }
    Ok((latencies, misses))
}
