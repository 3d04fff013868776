//! What the processes say, through `tracing`: every binary calls [`init`] first.
//!
//! - **stderr**: one line per event, `<process>[ <span fields>]: [<level>: ]<message>[ <fields>]`
//!   (info carries no level word: `sensor: stopped`; `ident episode=3: warning: …`). A closed
//!   stderr (a launcher that died) loses the line and never panics the process.
//! - **Filter**: `RUST_LOG` (tracing-subscriber's env filter: `debug`, `sensor=debug`, …);
//!   without it, `info` and above.
//! - **The bus**: warnings and errors also go to topic [`crate::topic::LOG`] as [`LogSample`]s
//!   once [`LogGuard::publish_to`] has joined the domain (earlier ones wait in a bounded queue),
//!   so the recorder writes them into the recording's log channel and the viewer shows them.
//!   The publishing runs on its own thread and never blocks the caller: a full queue drops the
//!   line (counted). Dropping the guard sends what is queued before the process ends.
//!
//! Spans carry where an event happened: the services open an `episode` span (field `episode`)
//! while they run one, and `sample` spans (field `k`) at trace level around each step.

use core::fmt;
use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields, FormattedFields};
use tracing_subscriber::layer::{Context, SubscriberExt as _};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt as _;
use tracing_subscriber::{EnvFilter, Layer};

use crate::{Header, LogSample, log_level};

/// Log lines queued for the bus at most; more are dropped (and counted).
pub const QUEUE: usize = 256;

/// How long dropping the guard waits for the queued lines to go out and the thread to leave.
const FLUSH_WAIT: Duration = Duration::from_millis(500);

// Lines are the common case: boxing them would allocate per line for a rare flush.
#[allow(clippy::large_enum_variant)]
enum Queued {
    Line(LogSample),
    /// Everything before it has been sent when the reply comes.
    Flush(SyncSender<()>),
    /// Send everything before it, leave the domain (the thread's node and port are released),
    /// then reply.
    Stop(SyncSender<()>),
}

/// Keeps the process's logging alive; drop it last (it sends what is still queued).
#[derive(Debug)]
pub struct LogGuard {
    process: &'static str,
    queue: SyncSender<Queued>,
    receiver: Mutex<Option<Receiver<Queued>>>,
    dropped: Arc<AtomicU64>,
    publisher: Option<std::thread::JoinHandle<()>>,
}

/// The queue of this process's publisher, once one publishes: what [`flush`] waits on.
static PUBLISHING: std::sync::OnceLock<SyncSender<Queued>> = std::sync::OnceLock::new();

/// Wait (at most [`FLUSH_WAIT`]) until every warning and error logged so far is on the bus: for
/// a process about to end abruptly (an injected fault), whose guard will not be dropped.
pub fn flush() {
    let Some(queue) = PUBLISHING.get() else {
        return;
    };
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    if queue.try_send(Queued::Flush(tx)).is_ok() {
        let _ = rx.recv_timeout(FLUSH_WAIT);
    }
}

/// Install the subscriber of process `process` (see the module docs). A second call in the
/// same process (tests) keeps the first subscriber; its guard still works.
pub fn init(process: &'static str) -> LogGuard {
    init_with(process, "")
}

/// [`init`] with more default directives (`target=level,…`) where `RUST_LOG` is not set: a
/// process quiets a library's message it has decided on (the viewer, Rerun's note that its
/// files have no footer).
pub fn init_with(process: &'static str, defaults: &str) -> LogGuard {
    use std::io::IsTerminal as _;
    let (queue, receiver) = std::sync::mpsc::sync_channel(QUEUE);
    let dropped = Arc::new(AtomicU64::new(0));
    let filter = filter(
        std::env::var(EnvFilter::DEFAULT_ENV).ok().as_deref(),
        defaults,
    );
    let stderr = tracing_subscriber::fmt::layer()
        .event_format(Lines { process })
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        // A failed write would be reported with `eprintln!`, which panics on a closed stderr.
        .log_internal_errors(false);
    let bus = ToBus {
        process,
        queue: queue.clone(),
        dropped: dropped.clone(),
        seq: AtomicU64::new(0),
    };
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(stderr)
        .with(bus)
        .try_init();
    LogGuard {
        process,
        queue,
        receiver: Mutex::new(Some(receiver)),
        dropped,
        publisher: None,
    }
}

impl LogGuard {
    /// Publish the queued warnings and errors (and every later one) on topic `frsba/log` of
    /// `domain`, from a thread with its own iceoryx2 node (`<process>-log`).
    pub fn publish_to<S: iceoryx2::service::Service>(&mut self, domain: &str) {
        let Some(receiver) = self.receiver.lock().ok().and_then(|mut r| r.take()) else {
            return;
        };
        let domain = domain.to_string();
        let node = format!("{}-log", self.process);
        self.publisher = std::thread::Builder::new()
            .name("log-publisher".into())
            .spawn(move || publish::<S>(&domain, &node, &receiver))
            .ok();
        if self.publisher.is_some() {
            let _ = PUBLISHING.set(self.queue.clone());
        }
    }

    /// Lines lost because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for LogGuard {
    /// Sends what is queued and leaves the domain cleanly (a node left behind would stay in
    /// /dev/shm); a publisher that does not answer within [`FLUSH_WAIT`] is left to the exit.
    fn drop(&mut self) {
        let Some(publisher) = self.publisher.take() else {
            return;
        };
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        if self.queue.send(Queued::Stop(tx)).is_ok() && rx.recv_timeout(FLUSH_WAIT).is_ok() {
            let _ = publisher.join();
        }
    }
}

/// The filter: `RUST_LOG` when set (invalid directives ignored), else `info` and `defaults`.
fn filter(rust_log: Option<&str>, defaults: &str) -> EnvFilter {
    match rust_log {
        Some(directives) => EnvFilter::builder()
            .with_default_directive(tracing::level_filters::LevelFilter::INFO.into())
            .parse_lossy(directives),
        // `info` first: a directive given replaces the builder's default level.
        None => EnvFilter::builder().parse_lossy(format!("info,{defaults}")),
    }
}

fn publish<S: iceoryx2::service::Service>(domain: &str, node: &str, queue: &Receiver<Queued>) {
    // Started by a restarted recorder before it subscribes: it must not remove its dead
    // predecessor's ports (`Bus::for_sink`).
    let outbox = match crate::Bus::<S>::leaving_dead_nodes(domain, node)
        .and_then(|bus| Ok((bus.lossy_outbox::<LogSample>(crate::topic::LOG)?, bus)))
    {
        Ok(o) => o,
        Err(e) => {
            crate::say!("{node}: cannot publish the log on the bus: {e}");
            return;
        }
    };
    while let Ok(q) = queue.recv() {
        match q {
            Queued::Line(line) => {
                // A sink that is gone or full loses the line; the log never stops a process.
                let _ = outbox.0.send(line);
            }
            Queued::Flush(done) => {
                let _ = done.send(());
            }
            Queued::Stop(done) => {
                drop(outbox);
                let _ = done.send(());
                return;
            }
        }
    }
}

fn ros_level(level: &Level) -> u8 {
    match *level {
        Level::ERROR => log_level::ERROR,
        Level::WARN => log_level::WARN,
        Level::INFO => log_level::INFO,
        _ => log_level::DEBUG,
    }
}

/// The stderr line format (see the module docs).
struct Lines {
    process: &'static str,
}

impl<S, N> FormatEvent<S, N> for Lines
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        write!(writer, "{}", self.process)?;
        if let Some(scope) = ctx.event_scope() {
            for span in scope.from_root() {
                let ext = span.extensions();
                if let Some(fields) = ext.get::<FormattedFields<N>>()
                    && !fields.is_empty()
                {
                    write!(writer, " {fields}")?;
                }
            }
        }
        write!(writer, ": ")?;
        match *event.metadata().level() {
            Level::ERROR => write!(writer, "error: ")?,
            Level::WARN => write!(writer, "warning: ")?,
            Level::INFO => {}
            Level::DEBUG => write!(writer, "debug: ")?,
            Level::TRACE => write!(writer, "trace: ")?,
        }
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// The message and fields of an event as one line (`text key=value …`).
#[derive(Default)]
struct Text(String);

impl Visit for Text {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.insert_str(0, value);
        } else {
            self.push(field, value);
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            self.0.insert_str(0, &format!("{value:?}"));
        } else {
            self.push(field, &format!("{value:?}"));
        }
    }
}

impl Text {
    fn push(&mut self, field: &Field, value: &str) {
        if !self.0.is_empty() {
            self.0.push(' ');
        }
        self.0.push_str(field.name());
        self.0.push('=');
        self.0.push_str(value);
    }
}

/// The episode a span is about (its field `episode`).
struct EpisodeOf(u64);

struct EpisodeVisitor(Option<u64>);

impl Visit for EpisodeVisitor {
    fn record_u64(&mut self, field: &Field, value: u64) {
        if field.name() == "episode" {
            self.0 = Some(value);
        }
    }

    fn record_debug(&mut self, _: &Field, _: &dyn fmt::Debug) {}
}

/// Queues warnings and errors for the bus.
struct ToBus {
    process: &'static str,
    queue: SyncSender<Queued>,
    dropped: Arc<AtomicU64>,
    seq: AtomicU64,
}

impl<S> Layer<S> for ToBus
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    fn on_new_span(
        &self,
        attrs: &tracing::span::Attributes<'_>,
        id: &tracing::span::Id,
        ctx: Context<'_, S>,
    ) {
        let mut v = EpisodeVisitor(None);
        attrs.record(&mut v);
        if let (Some(episode), Some(span)) = (v.0, ctx.span(id)) {
            span.extensions_mut().insert(EpisodeOf(episode));
        }
    }

    fn on_event(&self, event: &Event<'_>, ctx: Context<'_, S>) {
        let level = event.metadata().level();
        if *level > Level::WARN {
            return;
        }
        let mut text = Text::default();
        event.record(&mut text);
        // The event's own `episode` field, else the innermost episode span's.
        let mut own = EpisodeVisitor(None);
        event.record(&mut own);
        let episode = own
            .0
            .or_else(|| {
                ctx.event_scope(event).and_then(|scope| {
                    scope
                        .from_root()
                        .filter_map(|s| s.extensions().get::<EpisodeOf>().map(|e| e.0))
                        .last()
                })
            })
            .unwrap_or(0);
        let mut line = LogSample {
            header: Header {
                seq: self.seq.fetch_add(1, Ordering::Relaxed),
                episode,
                stamp_ns: crate::monotonic_ns(),
                ..Header::default()
            },
            wall_ns: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            level: ros_level(level),
            ..LogSample::default()
        };
        line.set_name(self.process);
        line.set_msg(&text.0);
        if let Err(TrySendError::Full(_)) = self.queue.try_send(Queued::Line(line)) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without RUST_LOG, a process's own default directives quiet one target and keep `info`
    /// for the rest (the viewer printed nothing at all); RUST_LOG decides alone when set.
    #[test]
    fn defaults_keep_info_and_rust_log_overrides_them() {
        use tracing::level_filters::LevelFilter;
        let hint = |f: EnvFilter| f.max_level_hint();
        assert_eq!(hint(filter(None, "")), Some(LevelFilter::INFO));
        assert_eq!(
            hint(filter(None, "re_log_encoding=error")),
            Some(LevelFilter::INFO)
        );
        assert_eq!(
            hint(filter(Some("debug"), "x=error")),
            Some(LevelFilter::DEBUG)
        );
        assert_eq!(hint(filter(Some("warn"), "")), Some(LevelFilter::WARN));
    }

    /// The stderr format: the process, the spans' fields, the level word (none for info), the
    /// message and its fields; debug lines only when the filter lets them through.
    #[test]
    fn lines_name_the_process_the_span_and_the_level() {
        #[derive(Clone, Default)]
        struct Buffer(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Buffer {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let buffer = Buffer::default();
        let writer = buffer.clone();
        let subscriber = tracing_subscriber::registry()
            .with(EnvFilter::new("info"))
            .with(
                tracing_subscriber::fmt::layer()
                    .event_format(Lines { process: "sensor" })
                    .with_ansi(false)
                    .with_writer(move || writer.clone()),
            );
        tracing::subscriber::with_default(subscriber, || {
            tracing::info!("stopped");
            let span = tracing::info_span!("episode", episode = 3_u64);
            let _e = span.enter();
            tracing::warn!(k = 5, "chamber reading stale");
            tracing::debug!("not shown at info");
            tracing::error!("cannot send");
        });
        let text = String::from_utf8(buffer.0.lock().unwrap().clone()).unwrap();
        assert_eq!(
            text,
            "sensor: stopped\n\
             sensor episode=3: warning: chamber reading stale k=5\n\
             sensor episode=3: error: cannot send\n"
        );
    }

    /// A warning logged inside an episode span reaches the bus topic with its level, process,
    /// episode and text; an info line does not.
    #[test]
    fn warnings_reach_the_log_topic_with_their_episode() {
        type S = iceoryx2::service::local::Service;
        let domain = crate::domain::OwnedDomain::new("logging");
        let bus = crate::Bus::<S>::new(domain.name(), "reader").unwrap();
        let inbox = bus.sink_inbox::<LogSample>(crate::topic::LOG).unwrap();
        let mut guard = init("tester");
        guard.publish_to::<S>(domain.name());
        {
            let span = tracing::info_span!("episode", episode = 7_u64);
            let _e = span.enter();
            tracing::info!("not for the bus");
            tracing::warn!(k = 12, "chamber reading stale");
        }
        tracing::error!(episode = 9_u64, "restarted");
        let mut got = None;
        for _ in 0..500 {
            if let Some(s) = inbox.receive().unwrap() {
                got = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let s = got.expect("no log line on the bus");
        assert_eq!(s.level, log_level::WARN);
        assert_eq!(s.name(), "tester");
        assert_eq!(s.header.episode, 7);
        assert_eq!(s.msg(), "chamber reading stale k=12");
        // An event that names its episode itself, outside any span.
        let s = (0..500)
            .find_map(|_| {
                std::thread::sleep(Duration::from_millis(10));
                inbox.receive().unwrap()
            })
            .expect("no second line");
        assert_eq!((s.level, s.header.episode), (log_level::ERROR, 9));
        std::thread::sleep(Duration::from_millis(50));
        assert!(inbox.receive().unwrap().is_none(), "an info line went out");
        drop(guard);
    }
}
