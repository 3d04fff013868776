//! The bench-log CSV reader (`frsba_study::bench_log::BenchLog`), the researcher's own data for
//! `frsba identify --input log.csv`.
//!
//! Oracle: an error names the file; a log that reads has three columns of equal length, at
//! least the rows identification needs, finite values and a finite positive sampling time.

use std::path::Path;

use frsba_study::bench_log::BenchLog;

use crate::harness::{Target, normalize};
use crate::rng::Rng;

pub const TARGET: Target = Target {
    name: "bench_log",
    seeds,
    run,
    mutate: Some(mutate),
    text: true,
    max_bytes: 1 << 16,
};

const NAME: &str = "fuzz-bench-log.csv";

fn seeds() -> Vec<Vec<u8>> {
    // A reordered, CRLF, quoted variant of a uniform log (the committed corpus has the plain one).
    let mut s = String::from("angle_deg,\"time_s\",pressure_kpa,note\r\n");
    for k in 0..120 {
        let t = k as f64 * 0.005;
        s.push_str(&format!(
            "{:.4},{t:.3},{:.3},\"a, b\"\r\n",
            (t * 3.0).sin() * 20.0,
            40.0 + t
        ));
    }
    vec![s.into_bytes()]
}

/// Structure-aware: one cell replaced by a number that stresses parsing or the checks.
fn mutate(data: &mut Vec<u8>, _other: &[u8], rng: &mut Rng) {
    let cells: Vec<usize> = (0..data.len())
        .filter(|&i| i == 0 || data[i - 1] == b',' || data[i - 1] == b'\n')
        .collect();
    if cells.is_empty() {
        return;
    }
    let start = *rng.pick(&cells);
    let end = data[start..]
        .iter()
        .position(|&b| b == b',' || b == b'\n' || b == b'\r')
        .map_or(data.len(), |p| start + p);
    let value = *rng.pick(&[
        "",
        "nan",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "0",
        "-0",
        "1e-320",
        "0.005",
        "\"1\"",
        "1,2",
        "time_s",
        "99999999999999999999",
    ]);
    data.splice(start..end, value.bytes());
}

fn run(input: &[u8]) -> Result<String, String> {
    match BenchLog::from_reader(input, Path::new(NAME)) {
        Err(e) => {
            let text = e.to_string();
            if !text.contains(NAME) {
                return Err(format!("the error does not name the file: {text}"));
            }
            // The variant and its wording, not the values.
            Ok(format!(
                "err {}",
                normalize(text.split(": ").nth(1).unwrap_or(""))
            ))
        }
        Ok(log) => {
            let n = log.time_s.len();
            if n < 100 || log.pressure_kpa.len() != n || log.angle_deg.len() != n {
                return Err(format!(
                    "a log that reads must have equal columns of ≥ 100 rows: {n}, {}, {}",
                    log.pressure_kpa.len(),
                    log.angle_deg.len()
                ));
            }
            if !(log.sample_time_s.is_finite() && log.sample_time_s > 0.0) {
                return Err(format!("sample time {} s", log.sample_time_s));
            }
            let all = log
                .time_s
                .iter()
                .chain(&log.pressure_kpa)
                .chain(&log.angle_deg);
            if let Some(v) = all.into_iter().find(|v| !v.is_finite()) {
                return Err(format!("a value that is not finite was accepted: {v}"));
            }
            Ok(format!("ok rows>={}", if n > 1000 { 1000 } else { 100 }))
        }
    }
}
