//! `frsba`: the paper's study, single closed-loop runs, identification from a bench log, and the
//! closed-loop benchmark. Arguments are parsed once into typed commands; every failure ends in
//! one clear message and a non-zero exit code.
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod bench;
mod bench_long;
mod bench_repeat;
mod bench_soak;
mod cli;
mod output;
mod recordings;
mod run;
mod stop;
mod study;
mod sweep;
mod trajectory;
mod up;
mod wt931;

use clap::Parser;
use std::process::ExitCode;

use crate::bench::*;
use crate::cli::*;
use crate::output::*;
use crate::run::*;
use crate::study::*;
use crate::up::*;

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let cli = Cli::parse();
    // Warnings of the cores and the orchestrator (stderr; RUST_LOG filters).
    let _log = frsba_wire::logging::init("frsba");
    if let Command::Up(a) = &cli.command {
        return match up(a) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("frsba: error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    let result = match &cli.command {
        Command::Up(_) => unreachable!("handled above"),
        Command::Study(a) => study(a),
        Command::Sweep(a) => sweep::sweep(a),
        Command::Run(a) => run(a),
        Command::Identify(a) => identify(a),
        Command::Report(a) => recordings::report(
            &a.input,
            a.json.as_deref(),
            a.out.as_deref(),
            a.config.as_deref(),
        ),
        Command::Export(a) => recordings::export(&a.input, &a.csv),
        Command::Bench(a) => bench(a),
        Command::Wt931(a) => wt931::wt931(a),
        Command::Stop(a) => stop::stop(a),
        Command::Trajectory(a) => trajectory::trajectory(a),
        Command::IpcPong { domain } => ipc_pong(domain),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("frsba: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adding_to_a_json_file_keeps_every_number_bit_for_bit() {
        // Numbers the default parser reads one ulp off (eM and C[u1] of a 120 s T3 run).
        let numbers = [1.6863605411956257_f64, 0.20133563390317638];
        let path = std::env::temp_dir().join(format!("frsba-json-{}.json", std::process::id()));
        write_json_file(&path, &serde_json::json!({ "indexes": numbers })).unwrap();
        add_to_json_file(&path, "recording", serde_json::json!({ "gaps": [] })).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        for (i, n) in numbers.iter().enumerate() {
            let read = back["indexes"][i].as_f64().unwrap();
            assert_eq!(read.to_bits(), n.to_bits(), "{n} came back as {read}");
        }
        assert_eq!(back["recording"]["gaps"], serde_json::json!([]));
    }

    /// No Rerun connection unless asked; `--connect-viewer` alone goes to loopback.
    #[test]
    fn up_connects_to_a_viewer_only_when_asked_and_then_on_loopback() {
        let up = |args: &[&str]| match Cli::try_parse_from(["frsba", "up"].iter().chain(args))
            .unwrap()
            .command
        {
            Command::Up(a) => a,
            other => panic!("{other:?}"),
        };
        let plain = up(&[]);
        assert!(plain.connect_viewer.is_none() && !plain.spawn_viewer);
        let url = up(&["--connect-viewer"]).connect_viewer.unwrap();
        assert_eq!(url, "rerun+http://127.0.0.1:9876/proxy");
        let there = up(&["--connect-viewer", "rerun+http://10.0.0.5:9876/proxy"]);
        assert_eq!(
            there.connect_viewer.as_deref(),
            Some("rerun+http://10.0.0.5:9876/proxy")
        );
    }
}
