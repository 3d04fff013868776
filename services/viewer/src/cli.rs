//! The viewer's own command line, parsed once into [`crate::service::ViewerConfig`].
//!
//! The shared service options (`--config`, `--plant`, `--domain`, `--cpu`, `--fault`) come
//! from [`frsba_service::ServiceArgs`], so every launcher starts the viewer like any other
//! service; the viewer itself reads no configuration.

use std::path::PathBuf;

use frsba_service::ServiceArgs;

use crate::service::ViewerConfig;
use crate::sink::Outputs;

/// Where `--connect` goes without a URL (the Rerun viewer's default gRPC proxy).
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Name of the .rrd inside `--out DIR`.
pub const RRD_IN_OUT_DIR: &str = "viewer.rrd";

/// The one-line description of `frsba-viewer --help`.
pub const ABOUT: &str =
    "Rerun sink: logs every topic of the pipeline to an .rrd file or a Rerun viewer";

/// What `frsba-viewer --help` says after the options.
pub const AFTER_HELP: &str = "At least one output: --save FILE.rrd, --out DIR (writes \
                              DIR/viewer.rrd), --spawn or --connect [URL]; a file and a live \
                              viewer may be combined.";

/// The viewer's arguments, beside the common service ones.
#[derive(Debug, clap::Args)]
pub struct ViewerArgs {
    /// Write the recording to this .rrd file (headless).
    #[arg(long, value_name = "FILE.rrd", conflicts_with = "out")]
    pub save: Option<PathBuf>,
    /// Run directory: write DIR/viewer.rrd (DIR is created).
    #[arg(long, env = "FRSBA_OUT", value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Spawn a Rerun viewer (the `rerun` executable on PATH) and stream to it (from the
    /// environment: true/false, 1/0, yes/no, on/off).
    #[arg(long, env = "FRSBA_VIEWER_SPAWN", value_parser = clap::builder::BoolishValueParser::new())]
    pub spawn: bool,
    /// Stream to a running Rerun viewer.
    #[arg(long, env = "FRSBA_VIEWER_CONNECT", value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_URL)]
    pub connect: Option<String>,
    /// Write per-topic received/lost counts and per-entity rows as JSON at exit.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// Recording name shown in the viewer (default: the iceoryx2 domain).
    #[arg(long)]
    pub name: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("no output: give --save FILE.rrd, --out DIR, --spawn or --connect [URL] (see --help)")]
    NoOutput,
    #[error("--out {}: cannot create the directory: {error}", dir.display())]
    OutDir { dir: PathBuf, error: std::io::Error },
}

impl ViewerArgs {
    /// The validated configuration (creates `--out DIR` if needed); the recording is named
    /// after the domain of `service` unless `--name` says otherwise.
    pub fn config(&self, service: &ServiceArgs) -> Result<ViewerConfig, CliError> {
        let save = match (&self.save, &self.out) {
            (Some(file), _) => Some(file.clone()),
            (None, Some(dir)) => {
                frsba_config::private::create_dir_all(dir).map_err(|error| CliError::OutDir {
                    dir: dir.clone(),
                    error,
                })?;
                Some(free_rrd_path(dir))
            }
            (None, None) => None,
        };
        let outputs = Outputs {
            save,
            spawn: self.spawn,
            connect: self.connect.clone(),
        };
        if outputs.is_empty() {
            return Err(CliError::NoOutput);
        }
        Ok(ViewerConfig {
            outputs,
            recording_name: self.name.clone().unwrap_or_else(|| service.domain.clone()),
            stats: self.stats.clone(),
        })
    }
}

/// `<dir>/viewer.rrd`, or after a restart the first of `viewer.1.rrd`, `viewer.2.rrd`, … that
/// does not exist yet: a restarted viewer never overwrites what its predecessor saved (as the
/// recorder's segments).
pub fn free_rrd_path(dir: &std::path::Path) -> PathBuf {
    let first = dir.join(RRD_IN_OUT_DIR);
    if !first.exists() {
        return first;
    }
    let stem = RRD_IN_OUT_DIR.trim_end_matches(".rrd");
    (1u32..)
        .map(|i| dir.join(format!("{stem}.{i}.rrd")))
        .find(|p| !p.exists())
        .unwrap_or(first)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// The command line `frsba_service::launch` parses for the viewer.
    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        service: ServiceArgs,
        #[command(flatten)]
        own: ViewerArgs,
    }

    impl Cli {
        fn config(&self) -> Result<ViewerConfig, CliError> {
            self.own.config(&self.service)
        }
    }

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("frsba-viewer").chain(args.iter().copied()))
    }

    #[test]
    fn an_output_is_required() {
        let err = parse(&[]).unwrap().config().unwrap_err();
        assert!(err.to_string().contains("--save"), "{err}");
    }

    #[test]
    fn out_dir_gives_viewer_rrd_and_is_created() {
        let dir = std::env::temp_dir().join(format!("frsba-viewer-cli-{}", std::process::id()));
        let c = parse(&["--out", dir.to_str().unwrap(), "--domain", "d1"])
            .unwrap()
            .config()
            .unwrap();
        assert_eq!(c.outputs.save, Some(dir.join("viewer.rrd")));
        assert!(dir.is_dir());
        assert_eq!(c.recording_name, "d1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn connect_has_a_default_url_and_combines_with_save() {
        let c = parse(&["--connect", "--save", "x.rrd"])
            .unwrap()
            .config()
            .unwrap();
        assert_eq!(c.outputs.connect.as_deref(), Some(DEFAULT_CONNECT_URL));
        assert_eq!(c.outputs.save, Some(PathBuf::from("x.rrd")));
        let c = parse(&["--connect", "rerun+http://10.0.0.1:9000/proxy"])
            .unwrap()
            .config()
            .unwrap();
        assert_eq!(
            c.outputs.connect.as_deref(),
            Some("rerun+http://10.0.0.1:9000/proxy")
        );
        assert!(parse(&["--save", "a.rrd", "--out", "d"]).is_err());
    }

    #[test]
    fn the_launchers_service_options_are_accepted() {
        let a = parse(&[
            "--config", "cfg", "--domain", "dom", "--cpu", "1", "--spawn", "--stats", "s.json",
        ])
        .unwrap();
        assert_eq!(a.service.cpu, Some(1));
        let c = a.config().unwrap();
        assert!(c.outputs.spawn);
        assert_eq!(c.stats, Some(PathBuf::from("s.json")));
    }
}
