//! How fast the viewer maps and logs: a synthetic tracking episode (5 samples per control
//! period, as the lockstep chain publishes them) through the same `Mapper` and `RerunSink`
//! (flushing every `FLUSH_ROWS` rows, as the service does) into an .rrd file, then closed.
//!
//! `cargo run --release -p service-viewer --example viewer_throughput -- [PERIODS] [FILE.rrd]`
//! (default 200 000 periods = 1000 s of simulated time). Prints wall times and rates; the
//! lockstep chain needs ≈ 30 000 periods/s (≈ 150 000 samples/s).
#![allow(clippy::unwrap_used)] // A measurement tool: any failure ends it.

use std::time::Instant;

use frsba_wire::{
    CoilSample, CommandSample, ControllerCode, EpisodeKind, EpisodeSample, Header,
    MeasurementSample, RawSample, TruthSample,
};
use service_viewer::mapping::{Incoming, Mapper};
use service_viewer::service::FLUSH_ROWS;
use service_viewer::sink::{Outputs, RerunSink};

fn main() {
    let mut args = std::env::args().skip(1);
    let periods: u64 = args.next().map_or(200_000, |s| s.parse().unwrap());
    let path = args.next().map_or_else(
        || std::env::temp_dir().join("frsba-viewer-throughput.rrd"),
        Into::into,
    );
    let ep = 42;
    let h = |k: u64| Header {
        seq: k,
        sample_time_ns: k * 5_000_000,
        episode: ep,
        pub_seq: k,
        ..Header::default()
    };
    let mut e = EpisodeSample {
        header: h(0),
        n_samples: periods,
        kind: EpisodeKind::Tracking.into(),
        controller: ControllerCode::Arc.into(),
        ..EpisodeSample::default()
    };
    e.set_trajectory_name("T1");
    let outputs = Outputs {
        save: Some(path.clone()),
        ..Outputs::default()
    };
    let mut sink = RerunSink::open(&outputs, "throughput").unwrap();
    let mut mapper = Mapper::new();
    let started = Instant::now();
    let mut mapping_s = 0.0;
    let mut sending_s = 0.0;
    mapper.push(1, Incoming::Episode(e));
    for k in 0..periods {
        let t0 = Instant::now();
        let x = (k as f64 * 0.005).sin();
        mapper.push(
            2,
            Incoming::Raw(RawSample {
                header: h(k),
                ..RawSample::default()
            }),
        );
        mapper.push(
            3,
            Incoming::Truth(TruthSample {
                header: h(k),
                angle_deg: 20.0 * x,
                pressure_kpa: 150.0 + x,
                ..TruthSample::default()
            }),
        );
        mapper.push(
            4,
            Incoming::Measurement(MeasurementSample {
                header: h(k),
                angle_deg: 20.0 * x + 0.1,
                chamber_kpa: 150.0 + x,
                supply_kpa: 400.0,
                ..MeasurementSample::default()
            }),
        );
        mapper.push(
            5,
            Incoming::Command(CommandSample {
                header: h(k),
                duty: [x.abs(), 1.0 - x.abs()],
                reference: [20.0 * x, 0.0, 0.0, 0.0],
                gamma_hat: [x, 2.0 * x, 3.0, 4.0, 5.0],
                mode: 1 + (k % 3) as u8,
                ..CommandSample::default()
            }),
        );
        mapper.push(
            6,
            Incoming::Coils(CoilSample {
                header: h(k),
                applied_duty: [x.abs(), 1.0 - x.abs()],
                ..CoilSample::default()
            }),
        );
        mapping_s += t0.elapsed().as_secs_f64();
        if mapper.buffered_rows() >= FLUSH_ROWS {
            let t1 = Instant::now();
            sink.write(mapper.drain()).unwrap();
            sending_s += t1.elapsed().as_secs_f64();
        }
    }
    let t1 = Instant::now();
    sink.write(mapper.finish()).unwrap();
    let rows = sink.rows_sent();
    sending_s += t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    sink.close(&mapper.summary_markdown()).unwrap();
    let closing_s = t2.elapsed().as_secs_f64();
    let total_s = started.elapsed().as_secs_f64();
    let samples = periods * 5 + 1;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "{periods} periods, {samples} samples, {rows} rows → {} ({bytes} bytes, {:.1} bytes/row)",
        path.display(),
        bytes as f64 / rows as f64
    );
    println!(
        "mapping {mapping_s:.3} s, send_columns {sending_s:.3} s, flush+finish {closing_s:.3} s, \
         total {total_s:.3} s"
    );
    println!(
        "end to end: {:.0} periods/s, {:.0} samples/s, {:.0} rows/s (the service's thread: {:.0} samples/s)",
        periods as f64 / total_s,
        samples as f64 / total_s,
        rows as f64 / total_s,
        samples as f64 / (mapping_s + sending_s)
    );
}
