//! The Rerun side: a [`rerun::RecordingStream`] to a file, a spawned viewer or a running one,
//! the [`crate::mapping::Batch`]es sent as columns, and the blueprint.
//!
//! Blueprint: the Rust SDK 0.36 builds blueprints (`rerun::blueprint`: containers, time-series
//! and text views, sent with `Blueprint::send`; still marked experimental). The layout depends
//! on the episodes, which the viewer learns only while it runs, so the blueprint is rebuilt and
//! sent again, active and default, whenever a subtree appears: one tab per subtree (each a grid
//! of views whose contents are queries relative to that subtree, so episodes never share a
//! plot), plus a `log` tab with every process's warnings and errors and a `viewer` tab with
//! the loss summary. A viewer that opens the file applies the last one.
//!
//! Timelines: `time` (the sample time) and `k` for the data; a log line also carries
//! `wall_time`, when it was logged (only that one for a line of no episode: switch to
//! `wall_time` to read the whole run's log in order).

use std::path::PathBuf;

use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Grid, Tabs, TextDocumentView, TextLogView,
    TimeSeriesView, Vertical,
};
use rerun::sink::{FileSink, FileSinkOptions, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};

use crate::layout::{LOG_TAB, View};
use crate::mapping::{Batch, LogRow, Subtree, SubtreeKind, gamma_panels, panels};

/// Timeline of the sample time (`header.sample_time_ns`, a duration).
pub const TIME: &str = "time";
/// Timeline of the control index (`header.seq`).
pub const SEQ: &str = "k";
/// Timeline of a log line's own clock (CLOCK_REALTIME when it was logged, a timestamp).
pub const WALL: &str = "wall_time";
/// Where the loss summary goes.
pub const SUMMARY: &str = "viewer/summary";
/// The Rerun application id of every frsba recording.
pub const APPLICATION_ID: &str = "frsba";
/// How long stopping waits for a live viewer to take the rest of the data.
pub const STREAM_FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    #[error("rerun: cannot open {what}")]
    Open {
        what: String,
        #[source]
        source: Cause,
    },
    #[error("rerun: no output given")]
    NoOutput,
    #[error("rerun: cannot log `{entity}`")]
    Log {
        entity: String,
        #[source]
        source: Cause,
    },
    #[error("rerun: cannot send the blueprint")]
    Blueprint(#[source] Cause),
    #[error("rerun: the live viewer did not take all data")]
    Flush(#[source] Cause),
}

/// Where the recording goes (any combination; at least one).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Outputs {
    /// Write an .rrd file.
    pub save: Option<PathBuf>,
    /// Spawn a Rerun viewer (the `rerun` executable on PATH) and stream to it.
    pub spawn: bool,
    /// Stream to a running viewer at this gRPC proxy URL.
    pub connect: Option<String>,
}

impl Outputs {
    pub fn is_empty(&self) -> bool {
        self.save.is_none() && !self.spawn && self.connect.is_none()
    }

    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(p) = &self.save {
            parts.push(format!("file {}", p.display()));
        }
        if self.spawn {
            parts.push("a spawned viewer".to_string());
        }
        if let Some(u) = &self.connect {
            parts.push(format!("viewer at {u}"));
        }
        parts.join(" + ")
    }
}

/// A live recording.
#[derive(Debug)]
pub struct RerunSink {
    rec: RecordingStream,
    rows_sent: u64,
    /// A live viewer is among the outputs: it gets every new layout at once.
    live: bool,
    /// The newest layout not yet sent (file only: it goes at the close).
    layout: Option<Vec<Subtree>>,
}

/// What Rerun (or the system) answered, kept whole for the chain of causes.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

fn open_error(what: impl Into<String>, e: impl Into<Cause>) -> SinkError {
    SinkError::Open {
        what: what.into(),
        source: e.into(),
    }
}

fn grpc_sink(url: &str) -> Result<GrpcSink, SinkError> {
    let uri = url
        .parse::<rerun::external::re_uri::ProxyUri>()
        .map_err(|e| open_error(format!("viewer URL `{url}`"), e))?;
    Ok(GrpcSink::new(uri))
}

/// The address a spawned viewer listens on: loopback. The `rerun` CLI's own default is
/// `0.0.0.0`, every interface: `--spawn` would open the run to the network.
pub const SPAWN_BIND: &str = "127.0.0.1";

/// How `--spawn` starts the viewer: Rerun's defaults (port 9876, `rerun` on PATH), bound to
/// [`SPAWN_BIND`]; the sink then connects to it on 127.0.0.1.
pub fn spawn_options() -> rerun::SpawnOptions {
    rerun::SpawnOptions {
        extra_args: vec!["--bind".into(), SPAWN_BIND.into()],
        ..rerun::SpawnOptions::default()
    }
}

impl RerunSink {
    /// Open every output of `outputs` as one recording named `recording_name`.
    pub fn open(outputs: &Outputs, recording_name: &str) -> Result<Self, SinkError> {
        let builder = RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(recording_name)
            .with_blueprint(blueprint(&[]));
        let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
        if let Some(path) = &outputs.save {
            // Owner-only: made here, Rerun's FileSink truncates it and keeps the mode.
            frsba_config::private::create_file(path)
                .map_err(|e| open_error(path.display().to_string(), e))?;
            // No footer: Rerun's encoder keeps an index entry per chunk in memory until it
            // writes the footer at the end, so with it the viewer's memory grows for as long
            // as the run lasts (rerun-io/rerun#12623; measured 4.6 MB per minute of a real-time
            // run). The file is a complete .rrd without it; `rerun rrd optimize` adds one.
            let sink = FileSink::with_options(
                path.clone(),
                FileSinkOptions {
                    write_footer: false,
                },
            )
            .map_err(|e| open_error(path.display().to_string(), e))?;
            sinks.push(Box::new(sink));
        }
        if outputs.spawn {
            let info = rerun::spawn(&spawn_options())
                .map_err(|e| open_error("a Rerun viewer (`rerun` on PATH)", e))?;
            sinks.push(Box::new(grpc_sink(&format!(
                "rerun+http://127.0.0.1:{}/proxy",
                info.port
            ))?));
        }
        if let Some(url) = &outputs.connect {
            sinks.push(Box::new(grpc_sink(url)?));
        }
        if sinks.is_empty() {
            return Err(SinkError::NoOutput);
        }
        let rec = builder
            .set_sinks(sinks)
            .map_err(|e| open_error(outputs.describe(), e))?;
        Ok(Self {
            rec,
            rows_sent: 0,
            live: outputs.spawn || outputs.connect.is_some(),
            layout: None,
        })
    }

    /// Rows sent so far.
    pub fn rows_sent(&self) -> u64 {
        self.rows_sent
    }

    /// Send a batch: styles and texts (static), one chunk per entity, then the new blueprint.
    pub fn write(&mut self, batch: Batch) -> Result<(), SinkError> {
        fn log_err(entity: &str, e: impl Into<Cause>) -> SinkError {
            SinkError::Log {
                entity: entity.to_string(),
                source: e.into(),
            }
        }
        for style in &batch.styles {
            let [r, g, b] = style.color;
            let lines = rerun::SeriesLines::new()
                .with_names([style.label.as_str()])
                .with_colors([rerun::Color::from_rgb(r, g, b)]);
            self.rec
                .log_static(style.path.as_str(), &lines)
                .map_err(|e| log_err(&style.path, e))?;
        }
        for (path, text) in &batch.texts {
            self.rec
                .log_static(
                    path.as_str(),
                    &rerun::TextDocument::from_markdown(text.as_str()),
                )
                .map_err(|e| log_err(path, e))?;
        }
        for column in batch.columns {
            let n = column.value.len() as u64;
            let scalars = rerun::Scalars::new(column.value)
                .columns_of_unit_batches()
                .map_err(|e| log_err(&column.path, e))?;
            self.rec
                .send_columns(
                    column.path.as_str(),
                    [
                        TimeColumn::new_duration_nanos(TIME, column.time_ns),
                        TimeColumn::new_sequence(SEQ, column.seq),
                    ],
                    scalars,
                )
                .map_err(|e| log_err(&column.path, e))?;
            self.rows_sent += n;
        }
        self.write_logs(&batch.logs)?;
        if let Some(layout) = batch.layout {
            // Rerun 0.36's `Blueprint::send` leaks what it builds the blueprint with (a
            // recording stream and its two threads, held in a reference cycle through its
            // memory sink): measured 1.5–3 MB of the viewer's memory per send. A file gets its
            // layout once, at the close; a live viewer gets each new one (one per episode).
            self.layout = Some(layout);
            if self.live {
                self.send_layout()?;
            }
        }
        Ok(())
    }

    /// Send the last layout, log the summary and finish the recording: the file first (it is
    /// complete whatever happens to a live viewer), then what a live viewer still has to receive, for at most
    /// [`STREAM_FLUSH_TIMEOUT`] (launchers SIGKILL a sink that takes longer to stop).
    pub fn close(mut self, summary_markdown: &str) -> Result<(), SinkError> {
        self.send_layout()?;
        self.rec
            .log_static(
                SUMMARY,
                &rerun::TextDocument::from_markdown(summary_markdown),
            )
            .map_err(|e| SinkError::Log {
                entity: SUMMARY.to_string(),
                source: e.into(),
            })?;
        // Flushes the batcher into the sinks, then drops the file sinks: that ends the file.
        self.rec.finalize_deferred_sinks();
        self.rec
            .flush_with_timeout(STREAM_FLUSH_TIMEOUT)
            .map_err(|e| SinkError::Flush(e.into()))
    }
}

/// Rerun's level of a ROS 2 level number (`frsba_wire::log_level`; 50 is ROS's FATAL).
pub fn text_log_level(level: u8) -> rerun::TextLogLevel {
    let name = match level {
        50.. => rerun::TextLogLevel::CRITICAL,
        40.. => rerun::TextLogLevel::ERROR,
        30.. => rerun::TextLogLevel::WARN,
        20.. => rerun::TextLogLevel::INFO,
        10.. => rerun::TextLogLevel::DEBUG,
        _ => rerun::TextLogLevel::TRACE,
    };
    rerun::TextLogLevel::from(name)
}

impl RerunSink {
    /// Send text log rows: one chunk per entity (and per set of timelines), `TextLog` with
    /// its level, on `wall_time` and, for a line placed in its episode, `time` and `k`.
    fn write_logs(&mut self, logs: &[LogRow]) -> Result<(), SinkError> {
        let mut groups: Vec<((&str, bool), Vec<&LogRow>)> = Vec::new();
        for row in logs {
            let key = (row.path.as_str(), row.at.is_some());
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, rows)) => rows.push(row),
                None => groups.push((key, vec![row])),
            }
        }
        for ((path, placed), rows) in groups {
            let log_err = |e: Cause| SinkError::Log {
                entity: path.to_string(),
                source: e,
            };
            let mut times = vec![TimeColumn::new_timestamp_nanos_since_epoch(
                WALL,
                rows.iter().map(|r| r.wall_ns),
            )];
            if placed {
                let at = |r: &LogRow| r.at.unwrap_or_default();
                times.push(TimeColumn::new_duration_nanos(
                    TIME,
                    rows.iter().map(|r| at(r).0),
                ));
                times.push(TimeColumn::new_sequence(SEQ, rows.iter().map(|r| at(r).1)));
            }
            let columns = rerun::TextLog::update_fields()
                .with_many_text(rows.iter().map(|r| r.text.as_str()))
                .with_many_level(rows.iter().map(|r| text_log_level(r.level)))
                .columns_of_unit_batches()
                .map_err(|e| log_err(e.into()))?;
            self.rec
                .send_columns(path, times, columns)
                .map_err(|e| log_err(e.into()))?;
        }
        Ok(())
    }

    /// Send the layout not yet sent, if any, as the active and default blueprint.
    fn send_layout(&mut self) -> Result<(), SinkError> {
        let Some(layout) = self.layout.take() else {
            return Ok(());
        };
        blueprint(&layout)
            .send(
                &self.rec,
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .map_err(|e| SinkError::Blueprint(e.into()))
    }
}

fn text_log(title: &str, origin: &str, queries: &[&str]) -> ContainerLike {
    TextLogView::new(title)
        .with_origin(format!("/{origin}"))
        .with_contents(queries.iter().map(|q| format!("+ $origin/{q}")))
        .into()
}

fn time_series(title: &str, origin: &str, queries: &[&str]) -> ContainerLike {
    TimeSeriesView::new(title)
        .with_origin(format!("/{origin}"))
        .with_contents(queries.iter().map(|q| format!("+ $origin/{q}")))
        .into()
}

/// The tab of one subtree.
fn subtree_tab(s: &Subtree) -> ContainerLike {
    let mut views: Vec<ContainerLike> = panels(s.kind)
        .iter()
        .map(|p| match p.view {
            View::Document => TextDocumentView::new(p.title)
                .with_origin(format!("/{}", s.path))
                .with_contents(p.queries.iter().map(|q| format!("+ $origin/{q}")))
                .into(),
            View::Log => text_log(p.title, &s.path, p.queries),
            View::Plot => time_series(p.title, &s.path, p.queries),
        })
        .collect();
    if gamma_panels(s.kind) {
        let gammas: Vec<ContainerLike> = (1..=5)
            .map(|i| {
                time_series(
                    &format!("γ̂{i} with bounds"),
                    &s.path,
                    &[&format!("gamma/g{i}/**")],
                )
            })
            .collect();
        // The γ̂ views after the tracking plots (before the log and the info), as one column
        // of five.
        let at = panels(s.kind)
            .iter()
            .position(|p| p.view != View::Plot)
            .unwrap_or(views.len());
        views.insert(at, Vertical::new(gammas).with_name("γ̂ with bounds").into());
    }
    let columns = if s.kind == SubtreeKind::Fit { 1 } else { 2 };
    Grid::new(views)
        .with_name(s.title.clone())
        .with_grid_columns(columns)
        .into()
}

/// One tab per subtree (identification records last, in one tab), then the log of every
/// process, then the viewer's summary.
pub fn blueprint(subtrees: &[Subtree]) -> Blueprint {
    let mut tabs: Vec<ContainerLike> = subtrees
        .iter()
        .filter(|s| s.kind != SubtreeKind::Fit)
        .map(subtree_tab)
        .collect();
    let fits: Vec<ContainerLike> = subtrees
        .iter()
        .filter(|s| s.kind == SubtreeKind::Fit)
        .map(subtree_tab)
        .collect();
    if !fits.is_empty() {
        tabs.push(
            Grid::new(fits)
                .with_name("identification fit")
                .with_grid_columns(2)
                .into(),
        );
    }
    tabs.push(
        TextLogView::new(LOG_TAB.title)
            .with_origin("/")
            .with_contents(LOG_TAB.queries.iter().map(|q| format!("+ {q}")))
            .into(),
    );
    tabs.push(
        TextDocumentView::new("viewer: received / lost")
            .with_origin(format!("/{SUMMARY}"))
            .into(),
    );
    Blueprint::new(Tabs::new(tabs))
        .with_auto_layout(false)
        .with_auto_views(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rerun` listens on 0.0.0.0 unless told otherwise; a spawned viewer must not.
    #[test]
    fn a_spawned_viewer_listens_on_loopback_and_the_default_url_is_loopback() {
        let args = spawn_options().extra_args;
        let bind = args
            .iter()
            .position(|a| a == "--bind")
            .map(|i| &args[i + 1]);
        assert_eq!(bind.map(String::as_str), Some("127.0.0.1"), "{args:?}");
        let url = crate::cli::DEFAULT_CONNECT_URL;
        assert!(url.starts_with("rerun+http://127.0.0.1:"), "{url}");
    }
}
