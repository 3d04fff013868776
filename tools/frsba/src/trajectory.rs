//! `frsba trajectory NAME`: the sampled reference of one trajectory, from the Rust core
//! (`frsba_signal::Trajectory`), for controllers written in other languages (the Python
//! controller's `frsba.controller` reads it once per trajectory instead of rebuilding T4's
//! clipped multi-sine itself).
//!
//! One row per control sample k = 0 … n − 1 at the study's sample rate, at t = k / sample_hz
//! (the time the sensor stamps sample k with on the simulated rig): θd, θ̇d, θ̈d, θd⁽³⁾ exactly as
//! the Rust controller's `Trajectory::sample` returns them. Numbers are printed in the shortest
//! form that reads back to the same f64, so a reader gets the core's values bit for bit.

use anyhow::{Context as _, Result, bail};
use clap::Args;
use std::io::Write as _;
use std::path::PathBuf;

use crate::cli::default_config_dir;

#[derive(Debug, Args)]
pub(crate) struct TrajectoryArgs {
    /// Trajectory name from trajectories.toml (T1, T2, T3, T4; case-insensitive).
    pub(crate) name: String,
    /// Configuration directory (trajectories.toml, and study.toml for the sample rate).
    #[arg(long, value_name = "DIR")]
    pub(crate) config: Option<PathBuf>,
    /// Length, s (default: the trajectory's own).
    #[arg(long, value_name = "S", conflicts_with = "samples")]
    pub(crate) duration_s: Option<f64>,
    /// Length in samples (as a tracking episode's `n_samples`).
    #[arg(long, value_name = "N")]
    pub(crate) samples: Option<u64>,
    /// Write CSV (header k,t_s,angle_deg,rate_dps,accel_dps2,jerk_dps3) here; `-` is stdout.
    #[arg(long, value_name = "OUT", conflicts_with = "json")]
    pub(crate) csv: Option<PathBuf>,
    /// Write JSON (name, sample_hz, and one array per column) here; `-` is stdout.
    #[arg(long, value_name = "OUT")]
    pub(crate) json: Option<PathBuf>,
}

/// More samples than any run asks for (24 h at 200 Hz), so a typo cannot fill the disk.
const MAX_SAMPLES: u64 = 86_400 * 200;

/// The sampled reference: columns of equal length.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct Table {
    name: String,
    sample_hz: f64,
    k: Vec<u64>,
    t_s: Vec<f64>,
    angle_deg: Vec<f64>,
    rate_dps: Vec<f64>,
    accel_dps2: Vec<f64>,
    jerk_dps3: Vec<f64>,
}

pub(crate) fn trajectory(args: &TrajectoryArgs) -> Result<()> {
    let dir = args.config.clone().unwrap_or_else(default_config_dir);
    let configs = frsba_study::ConfigSet::load(&dir, None)?;
    let table = table(&configs, &args.name, args.duration_s, args.samples)?;
    match (&args.csv, &args.json) {
        (Some(out), None) => write_to(out, |w| write_csv(&table, w)),
        (None, Some(out)) => write_to(out, |w| {
            serde_json::to_writer(&mut *w, &table)?;
            Ok(writeln!(w)?)
        }),
        (None, None) => bail!("say where the table goes: --csv OUT or --json OUT (`-`: stdout)"),
        (Some(_), Some(_)) => unreachable!("clap: --csv conflicts with --json"),
    }
}

/// Trajectory `name` of `configs` sampled at the study's rate for `duration_s` or `samples`
/// (default: its own duration).
pub(crate) fn table(
    configs: &frsba_study::ConfigSet,
    name: &str,
    duration_s: Option<f64>,
    samples: Option<u64>,
) -> Result<Table> {
    let Some(trajectory) = configs.trajectories.get(name) else {
        bail!(
            "trajectory {name}: no such trajectory in trajectories.toml (known: {})",
            configs.trajectories.names().collect::<Vec<_>>().join(", ")
        );
    };
    let sample_hz = configs.study.timing.sample_hz;
    let n = match (duration_s, samples) {
        (Some(d), _) => {
            if !(d.is_finite() && d > 0.0) {
                bail!("--duration-s {d}: must be a positive number of seconds");
            }
            (d * sample_hz).round() as u64
        }
        (None, Some(n)) => n,
        (None, None) => (trajectory.duration_s() * sample_hz).round() as u64,
    };
    if n == 0 || n > MAX_SAMPLES {
        bail!("{n} samples: must be in 1..={MAX_SAMPLES}");
    }
    let cap = usize::try_from(n)?;
    let mut t = Table {
        name: trajectory.name().to_string(),
        sample_hz,
        k: Vec::with_capacity(cap),
        t_s: Vec::with_capacity(cap),
        angle_deg: Vec::with_capacity(cap),
        rate_dps: Vec::with_capacity(cap),
        accel_dps2: Vec::with_capacity(cap),
        jerk_dps3: Vec::with_capacity(cap),
    };
    for k in 0..n {
        // As the sensor stamps sample k, and the controller stage samples the trajectory.
        let time_s = k as f64 / sample_hz;
        let s = trajectory.sample(time_s);
        t.k.push(k);
        t.t_s.push(time_s);
        t.angle_deg.push(s.angle_deg);
        t.rate_dps.push(s.rate_dps);
        t.accel_dps2.push(s.accel_dps2);
        t.jerk_dps3.push(s.jerk_dps3);
    }
    Ok(t)
}

fn write_csv(t: &Table, w: &mut dyn std::io::Write) -> Result<()> {
    writeln!(w, "k,t_s,angle_deg,rate_dps,accel_dps2,jerk_dps3")?;
    for i in 0..t.k.len() {
        // `{}` of an f64 is its shortest round-trip form.
        writeln!(
            w,
            "{},{},{},{},{},{}",
            t.k[i], t.t_s[i], t.angle_deg[i], t.rate_dps[i], t.accel_dps2[i], t.jerk_dps3[i]
        )?;
    }
    Ok(())
}

/// Run `write` on `out` (`-`: stdout), buffered, and flush; errors name the file.
fn write_to(
    out: &std::path::Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> Result<()>,
) -> Result<()> {
    if out.as_os_str() == "-" {
        let mut w = std::io::BufWriter::new(std::io::stdout().lock());
        let written = write(&mut w).and_then(|()| Ok(w.flush()?));
        // A reader that took what it wanted and closed the pipe (`| head`) is no error.
        return match written {
            Err(e)
                if e.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) =>
            {
                Ok(())
            }
            other => other,
        };
    }
    let file = frsba_config::private::create_file(out)
        .with_context(|| format!("cannot create {}", out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    write(&mut w).with_context(|| format!("cannot write {}", out.display()))?;
    w.flush()
        .with_context(|| format!("cannot write {}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn configs() -> frsba_study::ConfigSet {
        frsba_study::ConfigSet::load(&default_config_dir(), None).unwrap()
    }

    /// Every row is the core's sample at k / sample_hz, bit for bit through the CSV text; the
    /// length follows the trajectory, --duration-s or --samples.
    #[test]
    fn the_table_is_the_cores_reference_and_reads_back_bit_for_bit() {
        let configs = configs();
        let hz = configs.study.timing.sample_hz;
        for name in ["T1", "t3", "T4"] {
            let t = table(&configs, name, None, None).unwrap();
            let core = configs.trajectories.get(name).unwrap();
            assert_eq!(t.k.len() as u64, (core.duration_s() * hz).round() as u64);
            let mut text = Vec::new();
            write_csv(&t, &mut text).unwrap();
            let text = String::from_utf8(text).unwrap();
            let mut lines = text.lines();
            assert_eq!(
                lines.next(),
                Some("k,t_s,angle_deg,rate_dps,accel_dps2,jerk_dps3")
            );
            for (k, line) in lines.enumerate() {
                let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
                let s = core.sample(k as f64 / hz);
                assert_eq!(v[0], k as f64);
                assert_eq!(v[1].to_bits(), (k as f64 / hz).to_bits());
                let want = [s.angle_deg, s.rate_dps, s.accel_dps2, s.jerk_dps3];
                for (got, want) in v[2..].iter().zip(want) {
                    assert_eq!(got.to_bits(), want.to_bits(), "{name} k {k}");
                }
            }
        }
        assert_eq!(table(&configs, "T3", Some(1.0), None).unwrap().k.len(), 200);
        assert_eq!(table(&configs, "T3", None, Some(7)).unwrap().k.len(), 7);
    }

    #[test]
    fn a_bad_name_or_length_is_named() {
        let configs = configs();
        let e = table(&configs, "T9", None, None).unwrap_err().to_string();
        assert!(e.starts_with("trajectory T9: no such trajectory"), "{e}");
        assert!(e.contains("T1, T2, T3, T4"), "{e}");
        let e = table(&configs, "T3", Some(-1.0), None)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "--duration-s -1: must be a positive number of seconds");
        let e = table(&configs, "T3", None, Some(0))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("0 samples: must be in 1..="), "{e}");
    }
}
