//! The `frsba` binary end to end: bad input is rejected with the file, the field and the value
//! and a non-zero exit code; the commands write the JSON shapes scripts depend on.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// A private copy of `config/` with one file's text replaced by `edit`.
struct TempConfig {
    dir: PathBuf,
}

impl TempConfig {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("frsba-cli-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for entry in std::fs::read_dir(repo_config()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
            }
        }
        Self { dir }
    }

    fn edit(&self, file: &str, from: &str, to: &str) -> &Self {
        let path = self.dir.join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(from), "{file} has no `{from}`");
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
        self
    }

    fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }
}

impl Drop for TempConfig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The model file `frsba up` identifies on the repository's configuration (the comparison's
/// first seed), identified in process once for this binary: the identification over the
/// services gives it to the last bit and takes about 40 s in lockstep (the valve bench's 1010
/// runs). For the tests whose subject is the tracking run (`--model`).
fn repo_model() -> &'static Path {
    static MODEL: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| {
        use frsba_study::identification::{identify_plant, valve_bench_of};
        let configs = frsba_study::ConfigSet::load(&repo_config(), None).unwrap();
        let seed = configs.study.comparison.first_seed;
        let plant = frsba_study::study::plant_with_seed(&configs.plant, seed);
        let bench = valve_bench_of(&configs).unwrap();
        let id = identify_plant(&configs, &plant, &bench, "test").unwrap();
        let dir = std::env::temp_dir().join(format!("frsba-cli-model-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.toml");
        id.model_file.save(&path).unwrap();
        path
    })
}

fn frsba(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_frsba"))
        .args(args)
        .output()
        .expect("run frsba")
}

fn run_with(config: &TempConfig) -> Output {
    frsba(&[
        "run",
        "--config",
        config.dir.to_str().unwrap(),
        "--controller",
        "smc",
        "--trajectory",
        "T3",
        "--duration-s",
        "2",
    ])
}

fn assert_fails_naming(out: &Output, parts: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, stderr: {stderr}");
    for part in parts {
        assert!(stderr.contains(part), "stderr lacks `{part}`: {stderr}");
    }
}

#[test]
fn unknown_field_names_file_field_and_value() {
    let c = TempConfig::new("unknown");
    c.edit("plant.toml", "[chamber]\n", "[chamber]\nvolum_ml = 61.0\n");
    let out = run_with(&c);
    assert_fails_naming(
        &out,
        &[c.path("plant.toml").to_str().unwrap(), "volum_ml", "61.0"],
    );
}

#[test]
fn negative_volume_names_file_field_and_value() {
    let c = TempConfig::new("volume");
    let text = std::fs::read_to_string(c.path("plant.toml")).unwrap();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("volume_ml"))
        .unwrap()
        .to_string();
    c.edit("plant.toml", &line, "volume_ml = -60.0");
    let out = run_with(&c);
    assert_fails_naming(
        &out,
        &[
            c.path("plant.toml").to_str().unwrap(),
            "chamber.volume_ml",
            "-60",
        ],
    );
}

#[test]
fn a_bad_sensor_data_sheet_names_file_field_and_value() {
    let c = TempConfig::new("sensors");
    c.edit(
        "sensors.toml",
        "latency_samples = 1 ",
        "latency_samples = 40 ",
    );
    let out = run_with(&c);
    assert_fails_naming(
        &out,
        &[
            c.path("sensors.toml").to_str().unwrap(),
            "inclinometer.latency_samples",
            "40",
        ],
    );
}

#[test]
fn model_file_bounds_excluding_the_nominal_are_rejected() {
    let c = TempConfig::new("model");
    let model = c.path("model.toml");
    // A valid model file from a run, then broken by hand.
    let out = frsba(&[
        "run",
        "--config",
        c.dir.to_str().unwrap(),
        "--controller",
        "arc",
        "--trajectory",
        "T3",
        "--duration-s",
        "1",
        "--out",
        c.dir.join("run").to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(c.dir.join("run/model.toml")).unwrap();
    let start = text.find("[gamma.gamma1]").unwrap();
    let min_at = start + text[start..].find("min = ").unwrap();
    let end = min_at + text[min_at..].find('\n').unwrap();
    let broken = format!("{}min = 1e9{}", &text[..min_at], &text[end..]);
    std::fs::write(&model, broken).unwrap();
    let out = frsba(&[
        "run",
        "--config",
        c.dir.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--duration-s",
        "1",
    ]);
    assert_fails_naming(
        &out,
        &[model.to_str().unwrap(), "gamma.gamma1", "1000000000"],
    );
}

#[test]
fn trajectory_outside_the_angle_range_names_file_field_and_value() {
    let c = TempConfig::new("range");
    c.edit("trajectories.toml", "to_deg = 60", "to_deg = 95");
    let out = run_with(&c);
    assert_fails_naming(
        &out,
        &[
            c.path("trajectories.toml").to_str().unwrap(),
            "T1.steps[1].to_deg",
            "95",
        ],
    );
}

#[test]
fn unknown_trajectory_and_bad_duration_are_rejected() {
    let out = frsba(&["run", "--trajectory", "T9"]);
    assert_fails_naming(&out, &["--trajectory T9", "T1"]);
    let out = frsba(&["run", "--duration-s=-3"]);
    assert_fails_naming(&out, &["--duration-s -3"]);
}

#[test]
fn run_json_has_the_documented_keys() {
    let c = TempConfig::new("runjson");
    let json = c.path("run.json");
    let out = frsba(&[
        "run",
        "--config",
        c.dir.to_str().unwrap(),
        "--controller",
        "pid",
        "--trajectory",
        "T1",
        "--duration-s",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["controller"], "pid");
    assert_eq!(v["trajectory"], "T1");
    assert_eq!(v["simulated_s"], 3.0);
    for key in [
        "L2_e", "eM", "L2_u1", "L2_u2", "C_u1", "C_u2", "L2_qess", "qessM",
    ] {
        assert!(v["indexes"].get(key).is_some(), "missing indexes.{key}");
    }
    assert!(v["indexes"]["L2_e"].as_f64().unwrap() > 0.0);
}

#[test]
fn identify_reads_a_bench_log_and_rejects_a_bad_one() {
    let c = TempConfig::new("identify");
    // A bench log from a real excitation: the study's Data 1 as CSV.
    let log = c.path("bench.csv");
    let mut text = String::from("time_s,pressure_kpa,angle_deg\n");
    // Second-order response to a two-tone pressure, simulated here by explicit Euler at 0.1 ms
    // (a stand-in for a bench recording; a0 = 400, a1 = 28, b0 = 360).
    let p = |t: f64| {
        50.0 + 15.0 * (2.0 * std::f64::consts::PI * 0.3 * t).sin()
            + 10.0 * (2.0 * std::f64::consts::PI * 0.9 * t + 1.0).sin()
    };
    let (mut th, mut om, mut t) = (360.0 / 400.0 * p(0.0), 0.0f64, 0.0f64);
    for k in 0..8000 {
        text.push_str(&format!(
            "{:.4},{:.6},{:.6}\n",
            k as f64 * 0.005,
            p(k as f64 * 0.005),
            th
        ));
        for _ in 0..50 {
            let acc = -400.0 * th - 28.0 * om + 360.0 * p(t);
            th += 1e-4 * om;
            om += 1e-4 * acc;
            t += 1e-4;
        }
    }
    std::fs::write(&log, text).unwrap();
    let json = c.path("id.json");
    let out = frsba(&[
        "identify",
        "--input",
        log.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for (key, truth) in [("a0", 400.0), ("a1", 28.0), ("b0", 360.0)] {
        let value = v[key]["value"].as_f64().unwrap();
        assert!((value - truth).abs() / truth < 0.02, "{key} = {value}");
        assert!(v[key]["ci_low"].as_f64().unwrap() <= v[key]["ci_high"].as_f64().unwrap());
    }
    assert!(v["fit_pct"].as_f64().unwrap() > 99.0);

    let bad = c.path("bad.csv");
    std::fs::write(&bad, "time_s,angle_deg\n0,1\n").unwrap();
    let out = frsba(&["identify", "--input", bad.to_str().unwrap()]);
    assert_fails_naming(
        &out,
        &[bad.to_str().unwrap(), "missing column `pressure_kpa`"],
    );
}

#[test]
fn every_command_has_help() {
    for cmd in ["study", "run", "identify", "bench"] {
        let out = frsba(&[cmd, "--help"]);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage: frsba"));
    }
}

#[test]
fn up_runs_identification_then_tracking_and_cleans_up() {
    let dir = TempConfig::new("up");
    let json = dir.path("up.json");
    let run_dir = dir.path("run");
    let out = frsba(&[
        "up",
        "--out",
        run_dir.to_str().unwrap(),
        "--config",
        dir.dir.to_str().unwrap(),
        "--trajectory",
        "T1",
        "--duration-s",
        "4",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stdout: {stdout}\nstderr: {stderr}");
    for line in [
        "[ident] ident: a0",
        "[ident] C3 ARC on T1",
        "stopped `plant-sim`",
    ] {
        assert!(
            stdout.contains(line) || stderr.contains(line),
            "missing `{line}`: {stdout}"
        );
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["controller"], "arc");
    assert_eq!(v["simulated_s"], 4.0);
    // Reverse shutdown order: the job's controller first, the time master last.
    let text = format!("{stdout}{stderr}");
    let stop_of = |name: &str| text.find(&format!("stopping `{name}`")).unwrap();
    assert!(stop_of("controller") < stop_of("valve-driver"));
    assert!(stop_of("sensor") < stop_of("plant-sim"));
}

#[test]
fn up_with_a_bad_config_starts_nothing() {
    let c = TempConfig::new("upbad");
    c.edit(
        "study.toml",
        "sample_hz = 200.0    # Ts",
        "sample_hz = -5.0    # Ts",
    );
    let run_dir = c.path("run");
    let out = frsba(&[
        "up",
        "--out",
        run_dir.to_str().unwrap(),
        "--config",
        c.dir.to_str().unwrap(),
    ]);
    assert_fails_naming(
        &out,
        &[
            c.path("study.toml").to_str().unwrap(),
            "timing.sample_hz",
            "-5",
        ],
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("started `"));
}

#[test]
fn up_with_a_missing_service_binary_names_it_and_stops_the_rest() {
    let c = TempConfig::new("upmissing");
    let compose = c.path("pc.yaml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../process-compose.yaml"),
    )
    .unwrap();
    std::fs::write(
        &compose,
        text.replace("/frsba-controller\"", "/frsba-no-such-controller\""),
    )
    .unwrap();
    let run_dir = c.path("run");
    let out = frsba(&[
        "up",
        "--out",
        run_dir.to_str().unwrap(),
        "--config",
        c.dir.to_str().unwrap(),
        "--compose",
        compose.to_str().unwrap(),
    ]);
    assert_fails_naming(&out, &["frsba-no-such-controller"]);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("stopped `plant-sim`"), "{text}");
}

/// `frsba up` in real time: the controller is SIGKILLed during tracking, the supervisor
/// restarts it per its `on_failure` policy and the job still completes.
#[test]
fn up_restarts_a_killed_controller_and_tracking_resumes() {
    use std::io::{BufRead, BufReader};
    let c = TempConfig::new("upkill");
    let json = c.path("up.json");
    let run_dir = c.path("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_frsba"))
        .args([
            "up",
            "--out",
            run_dir.to_str().unwrap(),
            "--config",
            c.dir.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration-s",
            "8",
            "--model",
            repo_model().to_str().unwrap(),
        ])
        .arg("--json")
        .arg(&json)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let mut lines = Vec::new();
    let mut controller_pid = None;
    let mut killed = false;
    let mut tracking_since = None;
    while std::time::Instant::now() < deadline {
        match rx.recv_timeout(std::time::Duration::from_millis(100)) {
            Ok(line) => {
                if let Some(rest) = line.strip_prefix("[frsba-up] started `controller` (pid ") {
                    controller_pid = rest.split(')').next().map(str::to_string);
                }
                if line.contains("ident: relay Ku") {
                    tracking_since = Some(std::time::Instant::now());
                }
                lines.push(line);
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if !killed
            && let (Some(pid), Some(t)) = (&controller_pid, tracking_since)
            && t.elapsed() > std::time::Duration::from_secs(3)
        {
            Command::new("kill").args(["-KILL", pid]).status().unwrap();
            killed = true;
        }
    }
    let status = child.wait().unwrap();
    let text = lines.join("\n");
    assert!(killed, "never got to kill the controller:\n{text}");
    assert!(status.success(), "{text}");
    assert!(text.contains("restart 1 of 5"), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Commands came back after the restart: rows near the end of the run exist.
    assert!(v["indexes"]["samples"].as_u64().unwrap() > 800, "{v}");
    assert!(v["deadline_misses"].as_u64().is_some());
    assert!(v["latency_us"]["p99"].as_f64().is_some());
}

#[test]
fn the_study_shows_progress_on_a_terminal_and_stays_quiet_in_a_pipe() {
    let exe = env!("CARGO_BIN_EXE_frsba");
    let config = repo_config();
    let piped = frsba(&[
        "study",
        "--seeds",
        "2",
        "--config",
        config.to_str().unwrap(),
    ]);
    assert!(piped.status.success());
    let text = String::from_utf8_lossy(&piped.stderr);
    assert!(!text.contains("simulated ("), "progress in a pipe: {text}");
    // `script` runs the command on a pseudo-terminal (util-linux, on every Debian machine).
    let tty = Command::new("script")
        .args(["-qec"])
        .arg(format!(
            "{exe} study --seeds 2 --config {}",
            config.display()
        ))
        .arg("/dev/null")
        .output()
        .unwrap();
    assert!(tty.status.success());
    let text = String::from_utf8_lossy(&tty.stdout);
    assert!(
        text.contains("study: seed 2/2:") && text.contains("s simulated (100 %), ETA 0 s"),
        "no progress on a terminal: {text}"
    );
}

/// A wide interval (here 30 σ) reached below zero and the run stopped on the model file's own
/// check (`gamma.gamma1.min = -2214: must be > 0`), naming neither the file nor the setting.
/// Now that end is left out of Ωγ: the run completes, and the warning (printed, and kept in
/// model.toml) names the model field, the value and the setting.
#[test]
fn an_interval_reaching_below_zero_warns_naming_the_setting_and_the_run_completes() {
    let c = TempConfig::new("sigmas");
    c.edit(
        "ident.toml",
        "interval_sigmas = 3.0",
        "interval_sigmas = 30.0",
    );
    let out_dir = c.path("run");
    let out = frsba(&[
        "run",
        "--config",
        c.dir.to_str().unwrap(),
        "--controller",
        "arc",
        "--trajectory",
        "T1",
        "--duration-s",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for part in [
        "frsba run: warning: gamma.gamma1.min",
        "reaches -",
        "ident.toml srivc.interval_sigmas = k = 30",
    ] {
        assert!(stderr.contains(part), "stderr lacks `{part}`: {stderr}");
    }
    let model = std::fs::read_to_string(out_dir.join("model.toml")).unwrap();
    assert!(
        model.contains("warnings = [") && model.contains("interval_sigmas = k = 30"),
        "{model}"
    );
}

/// Settings valid one by one that cannot work together are refused before anything runs,
/// naming the file, the field, the value and the other file's setting (they stopped the
/// identification with `record too short: 500 samples, at least 802 needed`).
#[test]
fn an_estimation_record_too_short_for_the_ident_settings_names_both_files() {
    let c = TempConfig::new("lag");
    c.edit("ident.toml", "nw_lag_s = 1.0", "nw_lag_s = 40.0");
    let out = run_with(&c);
    assert_fails_naming(
        &out,
        &[
            c.path("study.toml").to_str().unwrap(),
            "field `estimation_s` = 60",
            "ident.toml srivc.discard_s = 2 s",
            "srivc.nw_lag_s = 40 s",
        ],
    );
}

#[test]
fn up_rejects_a_fault_for_an_unknown_process_or_of_an_unknown_kind() {
    let out = frsba(&[
        "up",
        "--fault",
        "nosuch=kill@10",
        "--out",
        "/nonexistent-dir/x",
    ]);
    assert_fails_naming(
        &out,
        &["--fault nosuch=kill@10", "no process `nosuch`", "sensor"],
    );
    let out = frsba(&["up", "--fault", "sensor=boom@3"]);
    assert_fails_naming(
        &out,
        &["--fault boom@3", "exit-at-start, exit@K, kill@K or stop@K"],
    );
    let out = frsba(&["up", "--fault", "sensor"]);
    assert_fails_naming(&out, &["--fault sensor: expected PROCESS=FAULT"]);
}
/// A recording damaged the two ways reported (bit flips that make a chunk claim a huge
/// record; 4 KiB of zeros): `frsba report` and `frsba export` neither panic nor abort; they
/// read what is readable and warn naming the file and the byte, or fail naming the file.
#[test]
fn report_and_export_of_a_damaged_recording_warn_naming_the_file_and_never_crash() {
    let dir = TempConfig::new("damaged");
    let run_dir = dir.path("run");
    let out = frsba(&[
        "up",
        "--out",
        run_dir.to_str().unwrap(),
        "--config",
        dir.dir.to_str().unwrap(),
        "--trajectory",
        "T1",
        "--duration-s",
        "4",
        "--model",
        repo_model().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(run_dir.join("recording.mcap")).unwrap();
    // A zstd chunk (one raw block) whose one record claims 2^40 bytes, after the first record.
    let mut content = vec![0x05u8];
    content.extend((1u64 << 40).to_le_bytes());
    content.extend([7u8; 30]);
    let mut zstd = vec![0x28, 0xB5, 0x2F, 0xFD, 0xA0];
    zstd.extend((content.len() as u32).to_le_bytes());
    zstd.extend(&(((content.len() as u32) << 3) | 1).to_le_bytes()[..3]);
    zstd.extend(&content);
    let mut body = vec![0u8; 16];
    body.extend((content.len() as u64).to_le_bytes());
    body.extend(0u32.to_le_bytes());
    body.extend(4u32.to_le_bytes());
    body.extend(b"zstd");
    body.extend((zstd.len() as u64).to_le_bytes());
    body.extend(&zstd);
    let first_end = 8 + 9 + u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    let mut huge = bytes[..first_end].to_vec();
    huge.push(0x06);
    huge.extend((body.len() as u64).to_le_bytes());
    huge.extend(&body);
    huge.extend(&bytes[first_end..]);
    // 4 KB of zeros inside the largest chunk's compressed data (at a fixed share of the file
    // they may land in a message index instead, which holds no data and whose damage no
    // framing check can see; chunk boundaries follow the recorder's wall-clock flushes).
    let mut at = 8;
    let mut largest = (0, 0);
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 && len > largest.1 {
            largest = (at + 9, len);
        }
        at += 9 + len;
    }
    assert!(largest.1 > 16_384, "no chunk large enough: {largest:?}");
    let middle = largest.0 + largest.1 / 2;
    let mut zeros = bytes.clone();
    zeros[middle - 2048..middle + 2048].fill(0);
    for (name, damaged) in [("huge-record.mcap", huge), ("zeros.mcap", zeros)] {
        let path = dir.path(name);
        std::fs::write(&path, damaged).unwrap();
        let csv = dir.path(&format!("{name}.csv"));
        let report_dir = dir.path(&format!("{name}.report"));
        for args in [
            vec![
                "report",
                path.to_str().unwrap(),
                "--out",
                report_dir.to_str().unwrap(),
            ],
            vec![
                "export",
                path.to_str().unwrap(),
                "--csv",
                csv.to_str().unwrap(),
            ],
        ] {
            let out = frsba(&args);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(
                out.status.code().is_some(),
                "{args:?} died by a signal: {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
            assert!(
                stderr.contains(&format!("{} is damaged", path.display()))
                    && stderr.contains("at byte"),
                "{args:?}: no warning naming the file and the byte: {stderr}"
            );
        }
    }
}
