//! `frsba bench --soak --duration-s S`: one real-time pipeline (plant-sim, sensor, controller,
//! valve-driver, the recorder and the viewer) tracking for S seconds, episodes of
//! `--episode-s` back to back (T1, T2, T3, T4 in turn: the orchestrator keeps every sample of an
//! episode until it ends, so one endless episode would measure the orchestrator's log, not the
//! pipeline), while
//!
//! - a sampler reads, every `--sample-every-s`, each process's RSS (`VmRSS` of
//!   /proc/PID/status), open descriptors (entries of /proc/PID/fd) and CPU (utime + stime of
//!   /proc/PID/stat over the interval), and the count and total size of the domain's files in
//!   /dev/shm;
//! - the bare 200 Hz hop loop of the real-time bench (`hop::paced_chain`: a timer tick, then 4
//!   event hops to a pong process and back) runs beside it for the whole time, in intervals of
//!   the episodes' length, so both see the same machine at the same moments (each adds its small
//!   load to the other's CPUs).
//!
//! At the end the sinks are stopped, the pipeline and the baseline are dropped, and the domains'
//! files in /dev/shm are listed (none is expected); every series gets a flatness verdict.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use frsba_orchestrator::orchestrator::Latency;
use frsba_pipeline::local;
use frsba_pipeline::names::{ALL_SERVICES, SINKS};
use frsba_study::claims::ControllerKind;
use frsba_study::outputs;
use frsba_wire::Bus;
use iceoryx2::service::ipc;

/// One process's figures at one sample (None: it could not be read, e.g. the process is gone).
#[derive(Debug, Clone, Copy, Default)]
struct ProcReading {
    rss_kib: Option<u64>,
    fds: Option<u64>,
    /// utime + stime, clock ticks.
    cpu_ticks: Option<u64>,
}

fn read_proc(pid: u32) -> ProcReading {
    let rss_kib = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.split_whitespace().next()?.parse().ok())
        });
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()
        .map(|d| d.count() as u64);
    let cpu_ticks = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            // After the command name in parentheses: utime is the 12th field, stime the 13th.
            let rest = stat.rsplit_once(')')?.1;
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
        });
    ProcReading {
        rss_kib,
        fds,
        cpu_ticks,
    }
}

/// Count and total size of a domain's files in /dev/shm.
fn shm_usage(domain: &str) -> (u64, u64) {
    let files = local::domain_files(domain);
    let bytes = files
        .iter()
        .filter_map(|f| std::fs::metadata(Path::new("/dev/shm").join(f)).ok())
        .map(|m| m.len())
        .sum();
    (files.len() as u64, bytes)
}

/// Total size of the files directly in `dir`.
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| e.metadata().ok())
                .filter(std::fs::Metadata::is_file)
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Clock ticks per second of /proc/PID/stat (USER_HZ).
fn clock_ticks_per_s() -> f64 {
    std::process::Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .unwrap_or(100.0)
}

fn load1() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The sampled series, one column per figure.
#[derive(Debug, Default, serde::Serialize)]
struct Series {
    t_s: Vec<f64>,
    load1: Vec<Option<f64>>,
    processes: BTreeMap<String, ProcSeries>,
    shm_files: Vec<u64>,
    shm_bytes: Vec<u64>,
    baseline_shm_files: Vec<u64>,
    /// recording.mcap + viewer.rrd (+ segments), growing by design.
    sink_dir_bytes: Vec<u64>,
}

#[derive(Debug, Default, serde::Serialize)]
struct ProcSeries {
    pid: u32,
    rss_kib: Vec<Option<u64>>,
    fds: Vec<Option<u64>>,
    /// CPU over the interval that ends at the sample, % of one CPU (None at the first).
    cpu_pct: Vec<Option<f64>>,
}

/// Sample every `every` until `stop` (at once, then every `every`).
fn sample(
    procs: &[(String, u32)],
    domain: &str,
    base_domain: &str,
    sink_dir: &Path,
    every: Duration,
    stop: &AtomicBool,
    t0: Instant,
) -> Series {
    let hz = clock_ticks_per_s();
    let mut series = Series::default();
    for (name, pid) in procs {
        series.processes.insert(
            name.clone(),
            ProcSeries {
                pid: *pid,
                ..ProcSeries::default()
            },
        );
    }
    let mut last: BTreeMap<&str, (f64, Option<u64>)> = BTreeMap::new();
    let mut n = 0u32;
    loop {
        let t = t0.elapsed().as_secs_f64();
        series.t_s.push(t);
        series.load1.push(load1());
        for (name, pid) in procs {
            let r = read_proc(*pid);
            let cpu_pct = match (last.get(name.as_str()), r.cpu_ticks) {
                (Some(&(t_prev, Some(prev))), Some(now)) if t > t_prev => {
                    Some(now.saturating_sub(prev) as f64 / hz / (t - t_prev) * 100.0)
                }
                _ => None,
            };
            last.insert(name, (t, r.cpu_ticks));
            if let Some(s) = series.processes.get_mut(name) {
                s.rss_kib.push(r.rss_kib);
                s.fds.push(r.fds);
                s.cpu_pct.push(cpu_pct);
            }
        }
        let (files, bytes) = shm_usage(domain);
        series.shm_files.push(files);
        series.shm_bytes.push(bytes);
        series.baseline_shm_files.push(shm_usage(base_domain).0);
        series.sink_dir_bytes.push(dir_bytes(sink_dir));
        n += 1;
        let next = t0 + every * n;
        while Instant::now() < next {
            if stop.load(Ordering::Relaxed) {
                return series;
            }
            std::thread::sleep(Duration::from_millis(50).min(next - Instant::now()));
        }
    }
}

/// One interval of the pipeline or of the baseline.
#[derive(Debug, Clone, serde::Serialize)]
struct Interval {
    /// The episode's trajectory (pipeline only).
    trajectory: Option<String>,
    start_s: f64,
    end_s: f64,
    /// Pipeline: windows without a coil schedule at their end; baseline: ticks passed while the
    /// hops ran.
    misses: u64,
    /// Pipeline only: samples without a command.
    missing_commands: Option<u64>,
    latency_us: Latency,
    error: Option<String>,
}

/// The bare 200 Hz hop loop, intervals of `length_s` one after the other until `stop` (the
/// interval running then is finished: it outlasts the pipeline, and the caller marks it).
fn baseline(
    domain: &str,
    length_s: f64,
    period_ns: u64,
    stop: &AtomicBool,
    t0: Instant,
) -> Vec<Interval> {
    let bus = match Bus::<ipc::Service>::new(domain, "bench-ping") {
        Ok(b) => b,
        Err(e) => {
            return vec![Interval {
                trajectory: None,
                start_s: 0.0,
                end_s: 0.0,
                misses: 0,
                missing_commands: None,
                latency_us: Latency::default(),
                error: Some(format!("baseline bus: {:#}", anyhow::Error::new(e))),
            }];
        }
    };
    let mut out = Vec::new();
    let periods = (length_s * 1e9 / period_ns as f64).round() as u64;
    while !stop.load(Ordering::Relaxed) {
        let start_s = t0.elapsed().as_secs_f64();
        let r = frsba_pipeline::hop::paced_chain(&bus, periods, 2, period_ns);
        let end_s = t0.elapsed().as_secs_f64();
        out.push(match r {
            Ok((lat, misses)) => Interval {
                trajectory: None,
                start_s,
                end_s,
                misses,
                missing_commands: None,
                latency_us: Latency::of(lat),
                error: None,
            },
            Err(e) => Interval {
                trajectory: None,
                start_s,
                end_s,
                misses: 0,
                missing_commands: None,
                latency_us: Latency::default(),
                error: Some(format!("baseline interval: {:#}", anyhow::Error::new(e))),
            },
        });
    }
    out
}

/// Least-squares slope (per hour), max − min, and the means of the first and the last `win_s`
/// of the points at or after `from_s`, with a verdict (when a `tolerance` is given): flat when
/// neither the first-to-last change nor the fitted change over the span exceeds it (absolute).
fn trend(
    t_s: &[f64],
    y: &[Option<f64>],
    from_s: f64,
    win_s: f64,
    tolerance: Option<f64>,
) -> serde_json::Value {
    let pts: Vec<(f64, f64)> = t_s
        .iter()
        .zip(y)
        .filter(|(t, _)| **t >= from_s)
        .filter_map(|(t, v)| Some((*t, (*v)?)))
        .collect();
    if pts.len() < 3 {
        return serde_json::json!({"points": pts.len(), "flat": null, "why": "fewer than 3 points after the warm-up"});
    }
    let n = pts.len() as f64;
    let (mt, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let slope_per_s = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let (t_first, t_last) = (pts[0].0, pts[pts.len() - 1].0);
    let mean_in = |a: f64, b: f64| {
        let v: Vec<f64> = pts
            .iter()
            .filter(|p| p.0 >= a && p.0 <= b)
            .map(|p| p.1)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let first = mean_in(t_first, t_first + win_s);
    let last = mean_in(t_last - win_s, t_last);
    let min = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let fitted_change = slope_per_s * (t_last - t_first);
    serde_json::json!({
        "points": pts.len(),
        "from_s": t_first,
        "to_s": t_last,
        "slope_per_h": slope_per_s * 3600.0,
        "fitted_change": fitted_change,
        "min": min,
        "max": max,
        "max_minus_min": max - min,
        "mean_first_window": first,
        "mean_last_window": last,
        "last_minus_first": last - first,
        "tolerance": tolerance,
        "flat": tolerance.map(|tol| (last - first).abs() <= tol && fitted_change.abs() <= tol),
    })
}

fn as_f64<T: Copy + Into<f64>>(v: &[Option<T>]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.map(Into::into)).collect()
}

fn u64_f64(v: &[Option<u64>]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.map(|x| x as f64)).collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Totals and medians of a set of intervals (the errors left out).
fn pooled(intervals: &[Interval]) -> serde_json::Value {
    let ok: Vec<&Interval> = intervals.iter().filter(|i| i.error.is_none()).collect();
    let pct = |f: fn(&Latency) -> f64| median(ok.iter().map(|i| f(&i.latency_us)).collect());
    serde_json::json!({
        "intervals": intervals.len(),
        "failed_intervals": intervals.len() - ok.len(),
        "misses": ok.iter().map(|i| i.misses).sum::<u64>(),
        "median_latency_us": {"p50": pct(|l| l.p50), "p99": pct(|l| l.p99), "p999": pct(|l| l.p999)},
        "max_latency_us": ok.iter().map(|i| i.latency_us.max).fold(0.0, f64::max),
    })
}

/// `frsba bench --soak --duration-s S [--episode-s E] [--sample-every-s D] [--write FILE]`.
pub fn run(args: &super::BenchArgs) -> Result<()> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(anyhow::anyhow!(
                "{name} {v}: must be a positive number of seconds"
            ))
        }
    };
    positive("--duration-s", args.duration_s)?;
    positive("--sample-every-s", args.sample_every_s)?;
    positive("--episode-s", args.episode_s)?;
    if args.episode_s < 1.0 {
        bail!("--episode-s {}: at least 1 s", args.episode_s);
    }
    let configs = args.config.load()?;
    let study = &configs.study;
    let seed = study.comparison.first_seed;
    let (id, tuning) = super::identified(&configs, seed)?;
    let trajectories = ["T1", "T2", "T3", "T4"]
        .iter()
        .map(|n| {
            configs
                .trajectories
                .get(n)
                .with_context(|| format!("trajectories.toml has no {n}"))
        })
        .collect::<Result<Vec<_>>>()?;
    // The episodes: --episode-s each, the last one shorter (a remainder under 1 s is dropped).
    let mut lengths_s = Vec::new();
    let mut left = args.duration_s;
    while left >= 1.0 {
        let l = args.episode_s.min(left);
        lengths_s.push(l);
        left -= l;
    }
    if lengths_s.is_empty() {
        bail!("--duration-s {}: at least 1 s", args.duration_s);
    }
    let period_ns = (1e9 / study.timing.sample_hz).round() as u64;
    let sink_dir = std::env::temp_dir().join(format!("frsba-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&sink_dir);
    std::fs::create_dir_all(&sink_dir).with_context(|| format!("create {}", sink_dir.display()))?;
    let load_before = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();

    // The baseline's domain is declared first, so it is dropped (its files removed) last.
    let base_domain = local::OwnedDomain::new("soakbase");
    let (mut runner, _) = super::t3_pipeline(args, &configs)?;
    let services = runner
        .services_mut()
        .context("the runner started no services")?;
    let domain = services.domain().to_string();
    let d = sink_dir.display().to_string();
    let viewer_stats = sink_dir.join("viewer-stats.json");
    let stats_arg = viewer_stats.display().to_string();
    services.add("recorder", &["--out", &d])?;
    services.add("viewer", &["--out", &d, "--stats", &stats_arg])?;
    let mut procs: Vec<(String, u32)> = ALL_SERVICES
        .iter()
        .chain(SINKS.iter())
        .filter_map(|n| Some((n.to_string(), services.pid(n)?)))
        .collect();
    if procs.len() != ALL_SERVICES.len() + SINKS.len() {
        bail!("soak: a service of the pipeline has no pid: {procs:?}");
    }
    let pong = super::Pong::start(
        std::process::Command::new(std::env::current_exe()?),
        base_domain.name(),
    )?;
    procs.push(("baseline-pong".into(), pong.0.id()));
    procs.push((
        "frsba-bench (orchestrator, baseline loop, sampler)".into(),
        std::process::id(),
    ));

    let stop = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let every = Duration::from_secs_f64(args.sample_every_s);
    let sampler = {
        let (procs, domain, base, dir, stop) = (
            procs.clone(),
            domain.clone(),
            base_domain.name().to_string(),
            sink_dir.clone(),
            Arc::clone(&stop),
        );
        std::thread::Builder::new()
            .name("soak-sampler".into())
            .spawn(move || sample(&procs, &domain, &base, &dir, every, &stop, t0))
            .context("start the sampler thread")?
    };
    let base_thread = {
        let (base, length_s, stop) = (
            base_domain.name().to_string(),
            args.episode_s,
            Arc::clone(&stop),
        );
        std::thread::Builder::new()
            .name("soak-baseline".into())
            .spawn(move || baseline(&base, length_s, period_ns, &stop, t0))
            .context("start the baseline thread")?
    };

    let mut episodes = Vec::new();
    for (i, &len) in lengths_s.iter().enumerate() {
        let trajectory = trajectories[i % trajectories.len()];
        let start_s = t0.elapsed().as_secs_f64();
        let r = runner.orchestrator().track_realtime(
            ControllerKind::Arc,
            &id.model,
            tuning.gains_for(trajectory),
            trajectory,
            len,
            seed,
            study.comparison.skip_s,
        );
        let end_s = t0.elapsed().as_secs_f64();
        let interval = match r {
            Ok((_run, stats)) => Interval {
                trajectory: Some(trajectory.name().to_string()),
                start_s,
                end_s,
                misses: stats.deadline_misses,
                missing_commands: Some(stats.missing_commands),
                latency_us: stats.latency_us,
                error: None,
            },
            Err(e) => Interval {
                trajectory: Some(trajectory.name().to_string()),
                start_s,
                end_s,
                misses: 0,
                missing_commands: None,
                latency_us: Latency::default(),
                error: Some(format!(
                    "episode {i} ({}): {:#}",
                    trajectory.name(),
                    anyhow::Error::new(e)
                )),
            },
        };
        eprintln!(
            "soak {:.0}/{:.0} s: episode {}/{} {}: {}",
            end_s,
            args.duration_s,
            i + 1,
            lengths_s.len(),
            trajectory.name(),
            match &interval.error {
                Some(e) => e.clone(),
                None => format!(
                    "misses {}, latency p50/p99/p99.9 {:.0}/{:.0}/{:.0} µs",
                    interval.misses,
                    interval.latency_us.p50,
                    interval.latency_us.p99,
                    interval.latency_us.p999
                ),
            }
        );
        episodes.push(interval);
    }
    // The pipeline is done: so is the sampling; the baseline finishes its interval.
    stop.store(true, Ordering::Relaxed);
    let wall_s = t0.elapsed().as_secs_f64();
    let series = sampler
        .join()
        .map_err(|_| anyhow::anyhow!("the sampler thread panicked"))?;
    let mut base_intervals = base_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the baseline thread panicked"))?;
    // An interval that ran past the pipeline's end was not beside it: not compared.
    let base_beyond = base_intervals
        .iter()
        .filter(|i| i.end_s > wall_s + 1.0)
        .count();
    base_intervals.retain(|i| i.end_s <= wall_s + 1.0);

    // The sinks finish their files; then what they received and lost.
    if let Some(services) = runner.services_mut() {
        services.stop_one("viewer");
        services.stop_one("recorder");
    }
    let recording_bytes = dir_bytes(&sink_dir);
    // Every segment (the recorder starts a new one every SEGMENT_CHUNKS chunks).
    let recorder = (|| -> Result<serde_json::Value, frsba_record::RecordError> {
        let (mut messages, mut lost, mut segments) = (0usize, 0u64, 0usize);
        for path in frsba_record::reader::segments_in(&sink_dir) {
            let rec = frsba_record::reader::read_file(&path)?;
            messages += rec.message_count();
            lost += rec
                .recorder_stats()
                .and_then(|m| m.get("lost.total"))
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0);
            segments += 1;
        }
        Ok(serde_json::json!({ "segments": segments, "messages": messages, "lost": lost }))
    })()
    .unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() }));
    let viewer: serde_json::Value = std::fs::read_to_string(&viewer_stats)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    drop(runner);
    drop(pong);
    let shm_left = local::domain_files(&domain);
    let base_name = base_domain.name().to_string();
    drop(base_domain);
    let base_shm_left = local::domain_files(&base_name);
    let _ = std::fs::remove_dir_all(&sink_dir);

    // Flatness after the warm-up: min(5 min, a sixth of the run); windows of the same length.
    let warmup_s = (args.duration_s / 6.0).min(300.0);
    let t = &series.t_s;
    let mut flatness = BTreeMap::new();
    for (name, p) in &series.processes {
        let rss = u64_f64(&p.rss_kib);
        let first_rss = rss.iter().flatten().copied().next().unwrap_or(0.0);
        flatness.insert(
            name.clone(),
            serde_json::json!({
                // RSS: within 2 % of its level or 1 MiB, whichever is more.
                "rss_kib": trend(t, &rss, warmup_s, warmup_s, Some((0.02 * first_rss).max(1024.0))),
                // Descriptors: not one more at the end than at the start of the window.
                "fds": trend(t, &u64_f64(&p.fds), warmup_s, warmup_s, Some(0.5)),
                // CPU: within half a point of one CPU.
                "cpu_pct": trend(t, &as_f64(&p.cpu_pct), warmup_s, warmup_s, Some(0.5)),
            }),
        );
    }
    let shm_files: Vec<Option<f64>> = series.shm_files.iter().map(|&v| Some(v as f64)).collect();
    let shm_bytes: Vec<Option<f64>> = series.shm_bytes.iter().map(|&v| Some(v as f64)).collect();
    let p99 = |v: &[Interval]| -> (Vec<f64>, Vec<Option<f64>>) {
        v.iter()
            .filter(|i| i.error.is_none())
            .map(|i| (i.end_s, Some(i.latency_us.p99)))
            .unzip()
    };
    let (pt, pp) = p99(&episodes);
    let (bt, bp) = p99(&base_intervals);
    let pipeline = pooled(&episodes);
    let base = pooled(&base_intervals);
    let ratio = |a: &serde_json::Value, b: &serde_json::Value| match (a.as_f64(), b.as_f64()) {
        (Some(a), Some(b)) if b > 0.0 => serde_json::json!(a / b),
        _ => serde_json::Value::Null,
    };
    let rss_flat = flatness
        .values()
        .all(|f| f["rss_kib"]["flat"].as_bool() == Some(true));
    let fds_flat = flatness
        .values()
        .all(|f| f["fds"]["flat"].as_bool() == Some(true));
    let summary = serde_json::json!({
        "wall_s": wall_s,
        "episodes": episodes.len(),
        "failed_episodes": episodes.iter().filter(|e| e.error.is_some()).count(),
        "rss_flat_every_process": rss_flat,
        "fds_flat_every_process": fds_flat,
        "shm_flat": {
            "files": trend(t, &shm_files, warmup_s, warmup_s, Some(0.0)),
            "bytes": trend(t, &shm_bytes, warmup_s, warmup_s, Some(0.0)),
        },
        "shm_files_left_after_end": shm_left,
        "baseline_shm_files_left_after_end": base_shm_left,
        "pipeline": pipeline,
        "baseline": base,
        "baseline_intervals_past_the_end_not_compared": base_beyond,
        "ratio_misses": ratio(&pipeline["misses"], &base["misses"]),
        "ratio_median_p99": ratio(&pipeline["median_latency_us"]["p99"], &base["median_latency_us"]["p99"]),
        "ratio_median_p50": ratio(&pipeline["median_latency_us"]["p50"], &base["median_latency_us"]["p50"]),
        "latency_p99_trend_us": {
            "pipeline": trend(&pt, &pp, warmup_s, warmup_s, None),
            "baseline": trend(&bt, &bp, warmup_s, warmup_s, None),
        },
        "recorder": recorder,
        "viewer": viewer,
        "sink_files_bytes_at_end": recording_bytes,
        "flatness_per_process": flatness,
    });
    eprintln!(
        "soak: {:.0} s, {} episodes ({} failed); RSS flat in every process: {rss_flat}; descriptors flat: {fds_flat}; /dev/shm left after the end: {} files (baseline {}); misses {} (baseline {}); median p99 {:.0} µs (baseline {:.0} µs)",
        wall_s,
        episodes.len(),
        summary["failed_episodes"],
        summary["shm_files_left_after_end"]
            .as_array()
            .map_or(0, Vec::len),
        summary["baseline_shm_files_left_after_end"]
            .as_array()
            .map_or(0, Vec::len),
        pipeline["misses"],
        base["misses"],
        pipeline["median_latency_us"]["p99"]
            .as_f64()
            .unwrap_or(f64::NAN),
        base["median_latency_us"]["p99"]
            .as_f64()
            .unwrap_or(f64::NAN),
    );
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "real-time soak: one pipeline (plant-sim, sensor, controller, valve-driver, recorder, viewer saving .rrd), ARC tracking T1..T4 in turn in back-to-back episodes at 200 Hz on CLOCK_MONOTONIC; beside it for the whole time the bare 200 Hz loop of 4 event hops per period (ping in this process, pong a child), in intervals of the episodes' length; every process sampled from /proc",
        "duration_s": args.duration_s,
        "episode_s": args.episode_s,
        "sample_every_s": args.sample_every_s,
        "warmup_s": warmup_s,
        "cpus": std::thread::available_parallelism().map_or(0, std::num::NonZeroUsize::get),
        "loadavg_before": load_before.trim(),
        "loadavg_after": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
        "domain": domain,
        "summary": summary,
        "episodes": episodes,
        "baseline_intervals": base_intervals,
        "series": series,
    });
    println!("{}", serde_json::to_string_pretty(&json["summary"])?);
    if let Some(path) = &args.write {
        super::write_json_file(path, &json)?;
        eprintln!("soak: wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_series_is_flat_and_a_growing_one_is_not() {
        let t: Vec<f64> = (0..100).map(|i| f64::from(i) * 10.0).collect();
        let level: Vec<Option<f64>> = t.iter().map(|_| Some(5000.0)).collect();
        let growing: Vec<Option<f64>> = t.iter().map(|t| Some(5000.0 + t)).collect();
        let f = trend(&t, &level, 100.0, 100.0, Some(10.0));
        assert_eq!(f["flat"], serde_json::json!(true), "{f}");
        assert_eq!(f["max_minus_min"], serde_json::json!(0.0));
        let g = trend(&t, &growing, 100.0, 100.0, Some(10.0));
        assert_eq!(g["flat"], serde_json::json!(false), "{g}");
        // 1 per s = 3600 per hour.
        assert!(
            (g["slope_per_h"].as_f64().unwrap() - 3600.0).abs() < 1e-6,
            "{g}"
        );
    }

    #[test]
    fn this_process_can_be_read() {
        let r = read_proc(std::process::id());
        assert!(r.rss_kib.is_some_and(|v| v > 0));
        assert!(r.fds.is_some_and(|v| v >= 3));
        assert!(r.cpu_ticks.is_some());
    }
}
